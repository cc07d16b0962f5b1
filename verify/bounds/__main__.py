"""``python -m verify.bounds``: the command line of :mod:`verify.cli`.

A package's ``__main__`` runs after the package itself was imported once as ``verify.bounds``, so the command
and the library are one module (no second copy under the name ``__main__``).
"""

import sys

from verify.cli import main

sys.exit(main())
