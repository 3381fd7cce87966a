"""``python -m interleaved_radiosity ...``: the command-line interface."""
import sys

from .operators.cli import main

sys.exit(main())
