"""``python -m tensegrity_eval.cli``: the ``tensegrity-eval`` command."""
import sys

from . import main

sys.exit(main())
