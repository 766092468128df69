"""``python -m compressor_dynamics_harness`` = ``compressor-fmu``."""
import sys

from .cli import main

sys.exit(main())
