"""The grid runner behind ablation.py, split by role:

- cells.py: the grids as data (each grid's cells, default seeds and epochs, options, the figure it composes);
- local.py: a cell's run directory (finished, resumable, to start again), Ctrl-C, the local executor;
- cluster.py: the Ray executor (the same interface; checkpoints travel through the launcher);
- records.py: records of finished cells, what made them, and how a cell matches one;
- figures.py: the composers;
- migrate.py: brings records written before provenance.json up to date.
"""
