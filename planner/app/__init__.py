"""The application layer: scenario files, the pipeline, the ``screwplan`` command, reports,
plots and design sweeps. The only layer that reads files or imports matplotlib, rich or dask."""
