"""Source-tree alias of the harness package: its modules live in ``../harness/``.

Installed (wheel or editable), ``compressor_dynamics_harness`` is ``harness/`` itself
(pyproject.toml maps it). Run from a checkout with ``PYTHONPATH=$PWD/fmu_src:$PWD``, this
folder is found first and points the package's search path at ``harness/``, so
``import compressor_dynamics_harness.cli`` loads ``harness/cli.py`` under the package's
own name (one copy of every module; ``python -m compressor_dynamics_harness`` works too).
"""
import os as _os

__path__ = [_os.path.join(_os.path.dirname(_os.path.dirname(_os.path.abspath(__file__))), "harness")]

_init = _os.path.join(__path__[0], "__init__.py")  # the package's own initialisation, if any
with open(_init, encoding="utf-8") as _f:
    exec(compile(_f.read(), _init, "exec"))
