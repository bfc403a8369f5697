"""NASA-TLX in a browser: from the end of a session's run to its TLX page served, and
the page's size.

A real ``csa study session`` (one corrective run per participant, the sine test device,
cut at 0.2 s) is walked for each of REPEAT participants of one study directory, its
prompts fed from a string. The time counted runs from the moment the run's record is
whole (the session echoes its outcome line) to the end of the first ``GET`` of the TLX
page (its form read whole by an HTTP client); the answers are then posted and the
session goes on. Figures:

- end of a run to the TLX page served, median and max (goal <= 0.5 s);
- the page's size with the 15 pairwise comparisons (goal < 100 kB) and its external
  references (``src``/``href``/``action`` to another host: goal none).

Run as ``python benchmarks/bench_tlx.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import io
import re
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

REPEAT = 5
GOAL_S = 0.5
GOAL_BYTES = 100_000


def _answers() -> dict:
    from csa_cli.report.tlx import PAIR_COLUMNS, PAIRS, SCALES

    form = {f"rating_{s}": "50" for s in SCALES}
    form.update({c: a for (a, _), c in zip(PAIRS, PAIR_COLUMNS, strict=True)})
    return form


class _Clock:
    """The session's echo: notes when a run ended, and on the TLX line fetches the page
    (timed), then answers it."""

    def __init__(self):
        self.run_end = None
        self.served: list[float] = []
        self.pages: list[bytes] = []
        self.threads: list[threading.Thread] = []

    def __call__(self, text: str) -> None:
        if re.match(r"\s+P\d+-.*: (cut|completed)", text):
            self.run_end = time.perf_counter()
        m = re.search(r"http://127\.0\.0\.1:\d+/", text)
        if m and text.startswith("NASA-TLX for"):
            self.threads.append(threading.Thread(target=self._fetch, args=(m.group(0),)))
            self.threads[-1].start()

    def _fetch(self, url: str) -> None:
        with urllib.request.urlopen(url, timeout=10) as r:
            page = r.read()
        self.served.append(time.perf_counter() - self.run_end)
        self.pages.append(page)
        data = urllib.parse.urlencode(_answers()).encode()
        urllib.request.urlopen(url + "submit", data=data, timeout=10).read()


def main() -> dict:
    """Run the benchmark, print a table, return the figures."""
    from csa_cli.study.session import run_session

    with tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp) / "s.yaml"
        study.write_text(yaml.safe_dump({
            "format": "csa.study/1", "name": "bench", "seed": 1,
            "tasks": [str(ROOT / "tasks" / "polishing.yaml")], "conditions": ["corrective"],
            "participants": REPEAT, "trials": 1, "until": 0.2,
            "session": {"device": "sine", "pairwise": "per_participant"},
        }))  # fmt: skip
        clock = _Clock()
        for p in range(1, REPEAT + 1):
            run_session(study, f"P{p:02d}", Path(tmp) / "d", stdin=io.StringIO("\n"),
                        echo=clock, browser=False)  # fmt: skip
        for t in clock.threads:
            t.join(10)
    page = clock.pages[0].decode()
    external = re.findall(r"(?:src|href|action)\s*=\s*['\"]?\s*(?:https?:)?//", page, re.I)
    res = {
        "run_end_to_page_median_s": float(np.median(clock.served)),
        "run_end_to_page_max_s": float(np.max(clock.served)),
        "page_bytes": len(clock.pages[0]),
        "page_external_refs": len(external),
    }
    print(f"NASA-TLX benchmark: {REPEAT} sessions of one 0.2 s live run each, then the page")
    med, mx = res["run_end_to_page_median_s"], res["run_end_to_page_max_s"]
    print(row("end of run to TLX page served, median", f"{med * 1e3:.1f} ms",
              f"goal <= {GOAL_S:g} s", med <= GOAL_S))  # fmt: skip
    print(row("end of run to TLX page served, max", f"{mx * 1e3:.1f} ms"))
    print(row("page size (with the 15 pairs)", f"{res['page_bytes'] / 1e3:.1f} kB",
              f"goal < {GOAL_BYTES / 1e3:g} kB", res["page_bytes"] < GOAL_BYTES))  # fmt: skip
    print(row("external references (src/href/action)", f"{res['page_external_refs']}",
              "goal 0", res["page_external_refs"] == 0))  # fmt: skip
    return res


if __name__ == "__main__":
    main()
