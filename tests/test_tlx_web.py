"""NASA-TLX in a browser: the page's checks over HTTP, the CSV csa report reads, the
loopback-only server; and the same page filled in by a real headless Chromium."""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from csa_cli.report.tlx import PAIR_COLUMNS, PAIRS, SCALES, read_tlx
from csa_cli.tlx.form import COLUMNS, pair_order
from csa_cli.tlx.server import TlxServer

ROOT = Path(__file__).resolve().parents[1]
CSA = [sys.executable, "-m", "csa_cli.cli"]
WHO = ("P02", "polishing", "corrective")
RATINGS = dict(zip(SCALES, (55, 10, 40, 25, 70, 5), strict=True))


def answers(with_pairs: bool = True, **over) -> dict:
    form = {f"rating_{s}": str(v) for s, v in RATINGS.items()}
    if with_pairs:  # the first of each pair, except mental, which always wins
        form.update({c: (a if b != "mental" else b) for (a, b), c in
                     zip(PAIRS, PAIR_COLUMNS, strict=True)})  # fmt: skip
    form.update(over)
    return {k: v for k, v in form.items() if v is not None}


def get(url: str, host: str | None = None) -> tuple[int, str]:
    req = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def post(url: str, form: dict, origin: str | None = None) -> tuple[int, str]:
    data = urllib.parse.urlencode(form).encode()
    headers = {"Origin": origin} if origin else {}
    req = urllib.request.Request(url + "submit", data=data, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


@pytest.fixture
def server(tmp_path):
    srv = TlxServer(tmp_path / "tlx.csv", *WHO, pairwise="per_participant")
    yield srv
    srv.close()


def test_submit_writes_the_row_csa_report_reads(server, tmp_path):
    status, html = get(server.url)
    assert status == 200 and "Mental Demand" in html and "Sources of workload" in html
    assert html.count("type='radio'") == 6 * 21 + 15 * 2
    assert not server.wait(0)
    status, html = post(server.url, answers())
    assert status == 200 and "received" in html
    assert server.wait(5)  # (set once the page is sent: the browser may have it first)
    data = read_tlx(tmp_path / "tlx.csv", {"polishing"})
    (r,) = data.responses
    assert (r.participant, r.task, r.condition) == WHO
    assert r.ratings == {s: float(v) for s, v in RATINGS.items()}
    assert r.weights["mental"] == 5 and sum(r.weights.values()) == 15
    assert r.weighted == pytest.approx(sum(r.weights[s] * RATINGS[s] for s in SCALES) / 15)
    assert (tmp_path / "tlx.csv").read_text().splitlines()[0] == ",".join(COLUMNS)


def test_missing_subscale_is_refused_beside_the_field_and_nothing_written(server, tmp_path):
    status, html = post(server.url, answers(rating_effort=None))
    assert status == 400
    assert "id='rating_effort-error'" in html and "choose a mark" in html
    assert "id='rating_mental-error'" not in html
    assert "id='rating_mental-55' value='55' aria-label='Mental Demand 55' checked" in html
    assert not (tmp_path / "tlx.csv").exists() and not server.wait(0)


@pytest.mark.parametrize("value", ["105", "-5", "42", "abc"])
def test_out_of_range_or_off_step_is_refused(server, tmp_path, value):
    status, html = post(server.url, answers(rating_physical=value))
    assert status == 400 and "id='rating_physical-error'" in html
    assert not (tmp_path / "tlx.csv").exists()


def test_pairs_must_be_complete_and_one_of_the_two(server, tmp_path):
    col = PAIR_COLUMNS[3]
    status, html = post(server.url, answers(**{col: "effort" if "effort" not in col else "x"}))
    assert status == 400 and f"id='{col}-error'" in html
    status, html = post(server.url, answers(**{PAIR_COLUMNS[0]: None}))
    assert status == 400 and f"id='{PAIR_COLUMNS[0]}-error'" in html
    assert not (tmp_path / "tlx.csv").exists()


def test_reload_after_submit_shows_it_was_received_and_a_second_is_refused(server, tmp_path):
    post(server.url, answers())
    before = (tmp_path / "tlx.csv").read_bytes()
    status, html = get(server.url)
    assert status == 200 and "already received" in html and "id='value-effort'>70<" in html
    assert "<form" not in html
    status, html = post(server.url, answers(rating_effort="0"))
    assert status == 409 and "not recorded" in html
    assert (tmp_path / "tlx.csv").read_bytes() == before
    # a new server for the same row (a reopened page) says the same
    with TlxServer(tmp_path / "tlx.csv", *WHO) as again:
        assert "already received" in get(again.url)[1]
    # --replace: one submission replaces the row, the others stay
    with TlxServer(tmp_path / "tlx.csv", "P03", *WHO[1:]) as other:
        assert post(other.url, answers())[0] == 200  # (P03 first: the pairs asked)
    with TlxServer(tmp_path / "tlx.csv", *WHO, replace=True) as rep:
        assert "<form" in get(rep.url)[1]
        assert post(rep.url, answers(with_pairs=False, rating_effort="0"))[0] == 200
    rows = {(r.participant, r.ratings["effort"]) for r in read_tlx(tmp_path / "tlx.csv").responses}
    assert rows == {("P02", 0.0), ("P03", 70.0)}


def test_the_wait_for_the_answers_ends_after_their_page_is_sent(tmp_path, monkeypatch):
    """csa study session closes the server (and may exit) as soon as the wait ends: that
    must not be before the participant's browser has its "received" page (it got a
    dropped connection under load: the wait ended when the row was written)."""
    from csa_cli.tlx import server as srv_mod

    made = threading.Event()
    page = srv_mod.received_page

    def slow_page(*args, **kwargs):
        time.sleep(0.4)  # (a loaded machine)
        html = page(*args, **kwargs)
        made.set()
        return html

    monkeypatch.setattr(srv_mod, "received_page", slow_page)
    got = []
    with TlxServer(tmp_path / "tlx.csv", *WHO) as srv:
        client = threading.Thread(target=lambda: got.append(post(srv.url, answers())))
        client.start()
        assert srv.wait(20)
        assert made.is_set(), "the wait ended before the page was made"
    client.join(20)
    assert got and got[0][0] == 200 and "received" in got[0][1].lower()


def test_pairwise_once_per_participant_is_copied_per_condition_is_asked_again(tmp_path):
    csv_path = tmp_path / "tlx.csv"
    with TlxServer(csv_path, *WHO) as s:
        post(s.url, answers())
    with TlxServer(csv_path, "P02", "polishing", "manual") as s:
        assert "Sources of workload" not in get(s.url)[1]
        assert post(s.url, answers(with_pairs=False))[0] == 200
    with TlxServer(csv_path, "P02", "polishing", "divisible", pairwise="per_condition") as s:
        assert "Sources of workload" in get(s.url)[1]
        assert post(s.url, answers(with_pairs=False))[0] == 400
    with TlxServer(csv_path, "P02", "rivets", "divisible", pairwise="none") as s:
        assert "Sources of workload" not in get(s.url)[1]
        assert post(s.url, answers(with_pairs=False))[0] == 200
    got = {(r.condition, r.task): r.weights for r in read_tlx(csv_path).responses}
    assert got[("manual", "polishing")] == got[("corrective", "polishing")] is not None
    assert got[("divisible", "rivets")] is None


def test_pair_order_is_seeded_by_names_and_covers_the_15_pairs():
    a = pair_order(*WHO)
    assert a == pair_order(*WHO) and a != pair_order("P03", *WHO[1:])
    assert sorted(tuple(sorted(p, key=SCALES.index)) for p in a) == sorted(PAIRS)


def test_page_is_self_contained_and_small(server):
    html = get(server.url)[1]
    assert len(html.encode()) < 100_000
    assert not re.search(r"(src|href|action)\s*=\s*['\"]?\s*(https?:)?//", html, re.I)
    assert "<script" not in html


def non_loopback_address() -> str | None:
    """An address of this machine other than loopback (None: it has none)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # (TEST-NET-1: nothing is sent)
            addr = s.getsockname()[0]
        except OSError:
            return None
    return None if addr.startswith("127.") or addr == "0.0.0.0" else addr


def test_bound_to_loopback_only_and_foreign_hosts_refused(server):
    assert server.httpd.server_address[0] == "127.0.0.1"
    addr = non_loopback_address()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try the page from")
    with pytest.raises(OSError):
        socket.create_connection((addr, server.port), timeout=2).close()
    # a page elsewhere reaching the server by a name of its own (DNS rebinding)
    assert get(server.url, host=f"evil.example:{server.port}")[0] == 403
    assert post(server.url, answers(), origin="http://evil.example")[0] == 403
    assert not server.wait(0)


def test_port_in_use_is_one_line_exit_2(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = subprocess.run([*CSA, "tlx", "serve", str(fake_study(tmp_path)), "--participant",
                              "P02", "--task", "polishing", "--condition", "corrective",
                              "--port", str(port), "--no-browser"],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.startswith("error: --port: cannot listen on 127.0.0.1:") and (
        res.stderr.count("\n") == 1
    )
    assert not (tmp_path / "study" / "tlx.csv").exists()


def fake_study(tmp_path: Path) -> Path:
    """A study directory's study.json with the rows csa tlx serve checks against."""
    d = tmp_path / "study"
    d.mkdir()
    rows = [{"participant": p, "task": "polishing", "condition": c}
            for p in ("P01", "P02") for c in ("manual", "corrective")]  # fmt: skip
    (d / "study.json").write_text(json.dumps({"format": "csa.study-dir/1", "rows": rows,
                                              "study": {}}))  # fmt: skip
    return d


def test_tlx_serve_subprocess_takes_one_submission_and_exits(tmp_path):
    d = fake_study(tmp_path)
    bad = subprocess.run([*CSA, "tlx", "serve", str(d), "--participant", "P9", "--task",
                          "polishing", "--condition", "corrective", "--no-browser"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "error: --participant: 'P9' is not in" in bad.stderr
    proc = subprocess.Popen([*CSA, "tlx", "serve", str(d), "--participant", "P02", "--task",
                             "polishing", "--condition", "corrective", "--no-browser"],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:\d+/", line).group(0)
        assert post(url, answers(rating_mental=None))[0] == 400
        assert post(url, answers())[0] == 200
        assert proc.wait(timeout=30) == 0
    finally:
        proc.kill()
    assert "received" in proc.stdout.read()
    assert len(read_tlx(d / "tlx.csv").responses) == 1


# -- a real browser ---------------------------------------------------------------------
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


@pytest.fixture
def browser(tmp_path):
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    if CHROMIUM is None or DRIVER is None:
        pytest.skip("no chromium + chromedriver on this machine (apt-get install chromium "
                    "chromium-driver; .ci/run installs them where apt-get may)")  # fmt: skip
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage"):  # fmt: skip
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path / 'profile'}")
    drv = webdriver.Chrome(service=Service(DRIVER), options=opts)
    # (a find after a click polls until the next page has it: a loaded machine is slow
    # to load it, and the element looked for is only on that page)
    drv.implicitly_wait(20)
    drv.set_page_load_timeout(30)
    yield drv
    drv.quit()


def fill(drv, ratings: dict, pairs: bool) -> None:
    from selenium.webdriver.common.by import By

    for s, v in ratings.items():
        drv.find_element(By.ID, f"rating_{s}-{v}").click()
    if pairs:
        for (a, b), col in zip(PAIRS, PAIR_COLUMNS, strict=True):
            drv.find_element(By.ID, f"{col}-{b if b == 'mental' else a}").click()


def test_browser_fills_the_form_with_a_reload_and_a_missing_rating(browser, tmp_path):
    from selenium.webdriver.common.by import By

    csv_path = tmp_path / "tlx.csv"
    with TlxServer(csv_path, *WHO) as srv:
        browser.get(srv.url)
        assert browser.find_element(By.ID, "participant").text == "P02"
        fill(browser, {"mental": 55, "physical": 10}, pairs=False)
        browser.refresh()  # a reload in the middle: nothing is written
        assert not csv_path.exists()
        # everything but frustration, then submit: refused, with a visible message
        fill(browser, {s: v for s, v in RATINGS.items() if s != "frustration"}, pairs=True)
        browser.find_element(By.ID, "submit").click()
        msg = browser.find_element(By.ID, "rating_frustration-error")
        assert msg.is_displayed() and "choose a mark" in msg.text
        assert browser.find_element(By.ID, "errors").is_displayed()
        assert not csv_path.exists()
        # the answers given are kept: only the missing one is needed
        assert browser.find_element(By.ID, "rating_effort-70").is_selected()
        browser.find_element(By.ID, "rating_frustration-5").click()
        browser.find_element(By.ID, "submit").click()
        assert "received" in browser.find_element(By.ID, "received").text
        assert srv.wait(5)
        browser.get(srv.url)  # reopened after the submission
        assert "already received" in browser.find_element(By.ID, "received").text
    (r,) = read_tlx(csv_path).responses
    assert r.ratings == {s: float(v) for s, v in RATINGS.items()}
    assert r.weights["mental"] == 5


def test_browser_cannot_reach_the_page_on_another_address(browser, tmp_path):
    from selenium.common.exceptions import WebDriverException

    addr = non_loopback_address()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try the page from")
    with TlxServer(tmp_path / "tlx.csv", *WHO) as srv:
        browser.set_page_load_timeout(10)
        try:
            browser.get(f"http://{addr}:{srv.port}/")
            text = browser.page_source
        except WebDriverException as exc:  # (a refused connection may surface as this)
            text = str(exc)
        assert "Mental Demand" not in text
        assert not srv.wait(0)
    assert not (tmp_path / "tlx.csv").exists()
