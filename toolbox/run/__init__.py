"""Running: :mod:`~toolbox.run.simulate` (one run, many runs, a streamed run), :mod:`~toolbox.run.trials`
(ILC over trials), :mod:`~toolbox.run.sweep` (batch sweeps on processes or Dask), and what a run writes
(:mod:`~toolbox.run.output`, :mod:`~toolbox.run.plotting`)."""
