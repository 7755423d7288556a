"""What a command works on: the cell file a user writes, read into the parts the library
takes, and the run folders that commands, scripts and notebooks write and resume.

- ``cell``: ``Cell`` and ``read_cell``, a cell
  file's settings; ``fields`` the table of its keys, ``values`` their checks and units,
  ``template`` the paper's cell as TOML.
- ``problem``: ``Problem``, a cell read once into its systems,
  scenario, weights, objectives and run options.
- ``checks``: what a problem must pass for a command before a run folder is made.
- ``runs``: new run folders, their config.json, resuming one, checkpoints, multi-process jobs;
  ``specs`` what a config.json must hold, ``recorded`` the cell and scenario it recorded.
- ``records``: the JSON a run records of certificates, gradient checks and Pareto points.
- ``gains_files``: the gains files runs write, read back for a scheme.
"""
