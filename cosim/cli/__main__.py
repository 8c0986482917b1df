"""``python -m cosim.cli``: the ``cosim`` command. It runs :func:`cosim.cli.main` of the
imported package, so that its exception classes are the ones the other modules import."""
import sys

from cosim.cli import main

sys.exit(main())
