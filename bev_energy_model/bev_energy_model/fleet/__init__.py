"""``bev fleet``: many logged drives re-estimated with the offline chain (core.chain) on Dask.

:mod:`.inputs` finds the drives (TUM trip CSVs, bags, folders, globs) and decodes one into a
core.chain.DriveInput; :mod:`.drive` runs one drive and scores it (the result row); :mod:`.results`
streams the rows to disk (a journal, then results.parquet / results.csv) and resumes;
:mod:`.summary` writes summary.md and the figures; :mod:`.runner` runs the drives on a Dask
cluster (local or a scheduler's).  No ROS here: a worker needs this package, numpy, scipy,
filterpy, mcap, pyarrow and dask/distributed, not rclpy.
"""
