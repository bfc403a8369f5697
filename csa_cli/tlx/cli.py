"""The ``csa tlx`` commands (registered by ``csa_cli.cli`` as ``tlx``)."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.group("tlx")
def tlx_group():
    """NASA-TLX questionnaires in a local web page."""


def study_target(study_dir, participant: str, task: str, condition: str):
    """(the study's TLX CSV, its pairwise mode) for a (participant, task, condition) of
    the study directory's design; a CsaError for one the design does not have."""
    from ..errors import CsaError
    from ..study.runner import STUDY_JSON, TLX_CSV

    out = Path(study_dir).resolve()
    try:
        doc = json.loads((out / STUDY_JSON).read_text(encoding="utf-8"))
        rows = doc["rows"]
    except (OSError, ValueError, KeyError, TypeError):
        raise CsaError(str(out), "is not a study directory (no readable study.json)") from None
    for field, value in (("participant", participant), ("task", task), ("condition", condition)):
        known = sorted({r[field] for r in rows})
        if value not in known:
            raise CsaError(f"--{field}", f"'{value}' is not in the study's design "
                           f"(it has: {', '.join(known)})")  # fmt: skip
    session = doc["study"].get("session") or {}
    return out / TLX_CSV, session.get("pairwise", "per_participant")


@tlx_group.command("serve")
@click.argument("study_dir", type=click.Path(file_okay=False))
@click.option("--participant", required=True)
@click.option("--task", required=True)
@click.option("--condition", required=True)
@click.option("--port", type=int, default=0, show_default=True,
              help="Port on 127.0.0.1 (0: one the OS picks, printed).")  # fmt: skip
@click.option("--no-browser", is_flag=True, help="Do not open the page in a browser.")
@click.option("--replace", is_flag=True,
              help="Let one submission replace answers already given for this row.")  # fmt: skip
def serve_cmd(study_dir, participant, task, condition, port, no_browser, replace):
    """Serve the NASA-TLX page of one participant, task and condition of STUDY_DIR on
    127.0.0.1 until it is answered (the answers go to STUDY_DIR/tlx.csv)."""
    from .server import serve_page

    csv_path, pairwise = study_target(study_dir, participant, task, condition)
    serve_page(csv_path, participant, task, condition, pairwise, port=port,
               browser=not no_browser, replace=replace, echo=lambda s: click.echo(s))  # fmt: skip
