"""``python -m tensegrity_eval.cli``: the ``tensegrity-eval`` command."""
import sys

from tensegrity_eval.cli import main

sys.exit(main())
