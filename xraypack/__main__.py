"""``python -m xraypack`` is the ``xraypack`` command."""

from .cli import main

# The guard matters: Dask and multiprocessing start workers by re-importing
# the main module, which must not run the command line again.
if __name__ == "__main__":
    raise SystemExit(main())
