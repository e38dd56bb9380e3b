"""The loop machinery, beneath everything else: validators (:mod:`~toolbox.core.schema`), the kinds' registry
(:mod:`~toolbox.core.registry`), discrete LTI helpers (:mod:`~toolbox.core.systems`), signals known before a
run (:mod:`~toolbox.core.signals`), filters, the block protocol (:mod:`~toolbox.core.blocks`), the one-sample
loop and its C driver (:mod:`~toolbox.core.loop`) with its compile cache (:mod:`~toolbox.core.cache`), the
trust boundaries (:mod:`~toolbox.core.trust`), memory bounds (:mod:`~toolbox.core.memory`), child processes
(:mod:`~toolbox.core.procs`) and the tracking metrics (:mod:`~toolbox.core.metrics`).

Nothing here knows the paper's parts: they sit one floor up, in :mod:`toolbox.parts`.
"""
