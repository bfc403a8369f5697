"""csa: corrective shared autonomy (Hagenow et al., RA-L 2021) as a toolkit.

The commands' work is a Python API as well (imported on first use, so ``csa --help``
stays fast)::

    import csa_cli as csa

    csa.fit_surface("surfaces/cowling.stl", "cowling.surface.yaml")
    csa.learn_task("tasks/polishing.yaml", "polishing.model")
    summary = csa.run_task("polishing.model", "runs/p1",
                           csa.RunOptions(condition="corrective", operator="expert"))
    csa.make_report(["runs/p1"], "report")
    csa.run_study("demos/study.yaml", "study", workers=2)

docs/api.md is the manual.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: name -> module of the public API
_API = {
    "fit_surface": "csa_cli.fit",
    "fit_mesh_file": "csa_cli.fit",
    "learn_task": "csa_cli.learn",
    "load_task": "csa_cli.files.task_file",
    "load_model": "csa_cli.files.model_file",
    "load_surface": "csa_cli.files.surface_file",
    "RunOptions": "csa_cli.loop.options",
    "run_task": "csa_cli.run",
    "ExpertConfig": "csa_cli.operators.expert",
    "BaselineExpertConfig": "csa_cli.operators.baseline",
    "MotorModel": "csa_cli.core.motor",
    "make_report": "csa_cli.report.build",
    "ReportOptions": "csa_cli.report.build",
    "load_study": "csa_cli.study.spec",
    "run_study": "csa_cli.study.runner",
    "study_status": "csa_cli.study.runner",
    "CsaError": "csa_cli.errors",
}
_RENAMED = {"study_status": "status", "fit_surface": "fit_surface_file"}

__all__ = sorted(_API)


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'csa_cli' has no attribute '{name}'")
    value = getattr(importlib.import_module(_API[name]), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), *__all__])
