"""The FreeCAD face's pieces that run without FreeCAD: the batch command line and the property table."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_batch_cli_and_parameters_need_no_freecad():
    """The console script's module imports without FreeCAD, and the property table matches OffsetParams."""
    code = textwrap.dedent("""
        import sys
        from freecad_workbench.batch_cli import build_parser, main
        from freecad_workbench.parameters import EXTRA_OPTIONS, FIXED_FIELDS, PARAMETERS, core_defaults
        from varoffset_core import OffsetParams
        assert "FreeCAD" not in sys.modules
        core = OffsetParams().as_dict()
        exposed = {p.field for p in PARAMETERS}
        assert set(core) == exposed | set(FIXED_FIELDS), set(core) ^ exposed
        assert all(core[k] == v for k, v in core_defaults().items()), core_defaults()
        assert all(core[k] == v for k, v in FIXED_FIELDS.items())
        args = build_parser().parse_args(["x.FCStd"])
        assert args.angular_deflection == EXTRA_OPTIONS["angular_deflection"][3]
        assert args.solid_max_faces == EXTRA_OPTIONS["solid_max_faces"][3]
        assert args.linear_deflection is EXTRA_OPTIONS["linear_deflection"][3]
        print("ok")
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", "")))
    assert done.stdout.strip() == "ok", done.stderr
