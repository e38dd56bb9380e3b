"""Where a method becomes blocks: the grammar of method names (:mod:`~toolbox.assembly.methods`) and the one
place a scenario and a method are assembled into a loop (:mod:`~toolbox.assembly.assemble`)."""
