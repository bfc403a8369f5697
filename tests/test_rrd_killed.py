"""A killed run's ``log.rrd`` is read by Rerun's own reader up to its last complete message.

The SDK writes the file as a stream of messages and its footer (the manifest) only at
the end, so after SIGKILL the file has no footer and may end inside a message. Rerun's
``rerun.chunk.RrdReader(path).stream()`` warns ("no footer/manifest") and yields every
complete message before the cut; its ``store()`` (the lazy, manifest-based access) does
not take such a file, and ``rerun rrd verify`` asks for ``--check-footers false``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from csa_cli.logs.rrd import BATCH_S
from csa_cli.logs.synthetic import synthetic_run

ROOT = Path(__file__).resolve().parents[1]
DURATION_S, KILL_AT_S = 12.0, 11.5


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A synthetic run's logger (``log.rrd`` only, in the run's process) killed at
    KILL_AT_S, after two batches of time series went to the SDK; and the run."""
    d = tmp_path_factory.mktemp("killed-rrd")
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        from csa_cli.logs.logger import RunLogger
        from csa_cli.logs.synthetic import synthetic_run, tick_records
        run = synthetic_run({DURATION_S})
        logger = RunLogger({str(d)!r}, run.config, run.scene, formats=("rrd",))
        for t, rec in tick_records(run):
            logger.tick(t, rec)
            if t >= {KILL_AT_S}:
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    return d / "log.rrd", synthetic_run(DURATION_S)


def read_chunks(path: Path) -> list:
    """Every chunk Rerun's reader yields (its 'no footer' warning checked and dropped)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        chunks = list(RrdReader(str(path)).stream())
    assert any("no footer" in str(w.message) for w in said)
    return chunks


def plot_values(chunks, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(times s, values) of a one-series plot, in time order."""
    times, values = [], []
    for chunk in chunks:
        if chunk.entity_path == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = [c for c in batch.schema.names if c.endswith(":scalars")][0]
            times.append(batch.column("time").cast("int64").to_numpy() * 1e-9)
            values.append([v[0] for v in batch.column(col).to_pylist()])
    order = np.argsort(np.concatenate(times))
    return np.concatenate(times)[order], np.concatenate(values)[order]


def test_a_killed_rrd_reads_to_its_last_complete_message(killed):
    path, run = killed
    chunks = read_chunks(path)
    assert len(chunks) > 0
    config = [c for c in chunks if c.entity_path == "/config"][0].to_record_batch()
    text = config.column([n for n in config.schema.names if n.endswith(":text")][0])
    assert json.loads(text.to_pylist()[0][0])["config"] == run.config
    assert not [c for c in chunks if c.entity_path == "/summary"]  # (never written)
    t, rate = plot_values(chunks, "/plots/rate")
    # at least the first batch whole (the last one may still have been in the SDK's
    # hands), nothing past the kill, and every value the run's own
    assert BATCH_S - 1e-3 <= t[-1] <= KILL_AT_S
    n = len(t)
    np.testing.assert_allclose(t, run.ticks["t"][:n], atol=1e-9)
    np.testing.assert_array_equal(rate, run.ticks["rate"][:n])


def test_a_killed_rrd_cut_anywhere_reads_a_prefix(killed, tmp_path):
    path, _run = killed
    raw = path.read_bytes()
    whole = len(read_chunks(path))
    seen = []
    for frac in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{frac}.rrd"
        cut.write_bytes(raw[: int(len(raw) * frac) + 7])  # (inside a message, likely)
        seen.append(len(read_chunks(cut)))
    assert 0 < seen[0] <= seen[1] <= seen[2] <= whole


def test_rerun_verify_takes_a_killed_rrd_without_its_footer_check(killed):
    path, _run = killed
    # (the rerun CLI is installed with rerun-sdk, a dependency: beside this Python)
    cli = shutil.which("rerun", path=os.path.dirname(sys.executable))
    assert cli is not None, "no rerun CLI beside this Python: rerun-sdk is not installed whole"
    strict = subprocess.run([cli, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert strict.returncode != 0 and "footer" in strict.stderr.lower()
    lenient = subprocess.run([cli, "rrd", "verify", "--check-footers", "false", str(path)],
                             capture_output=True, text=True)  # fmt: skip
    assert lenient.returncode == 0, lenient.stderr
