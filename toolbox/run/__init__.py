"""Running: :mod:`~toolbox.run.simulate` (one run, many runs, a streamed run, of any method) over
:mod:`~toolbox.run.trials` (ILC over trials) and :mod:`~toolbox.run.single` (one run of a single-run method),
:mod:`~toolbox.run.sweep` (batch sweeps on processes or Dask), and what a run writes
(:mod:`~toolbox.run.output`, :mod:`~toolbox.run.plotting`)."""
