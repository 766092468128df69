"""``python -m harness`` = ``compressor-fmu``."""
import sys

from .cli import main

sys.exit(main())
