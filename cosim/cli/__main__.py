"""``python -m cosim.cli``: the ``cosim`` command. It runs :func:`cosim.cli.main` of the
imported package, so that its exception classes are the ones the other modules import;
the guard keeps the worker processes of a local sweep (which import the main module
again) from running the command a second time."""
import sys

from cosim.cli import main

if __name__ == "__main__":
    sys.exit(main())
