"""Shared by the vendor-FMU tests: the C FMU builder (tests/fmus/build_c.py, loaded by path) and
the mapping of vendor_jack's variables onto the canonical signals."""

import importlib.util
import sys
from pathlib import Path

HERE = Path(__file__).parent
_spec = importlib.util.spec_from_file_location("build_c", HERE / "fmus" / "build_c.py")
build_c = sys.modules.get("build_c")
if build_c is None:
    build_c = importlib.util.module_from_spec(_spec)
    sys.modules["build_c"] = build_c
    _spec.loader.exec_module(build_c)

# vendor_jack (mm, bar, its own names) onto the canonical signals; it has no temperatures
JACK = {"u_P": {"name": "valveP.u"}, "u_N": {"name": "valveN.u"},
        "y": {"name": "jack.x_piston", "unit": "mm"}, "v": {"name": "jack.v_piston"},
        "a": {"name": "jack.a_piston"}, "p_P": {"name": "chamberP.p"}, "p_N": {"name": "chamberN.p"},
        "T_P": {"constant": 293.15}, "T_N": {"constant": 293.15}}
