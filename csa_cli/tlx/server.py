"""The NASA-TLX page's web server: the standard library's ``ThreadingHTTPServer`` on
127.0.0.1 only, for one (participant, task, condition).

``GET /`` shows the questionnaire, or, once the answers are in the study's TLX CSV, the
page that says so (a reload, a reopened tab, a second browser: the same). ``POST
/submit`` checks the form (:func:`~csa_cli.tlx.form.check_submission`): a wrong or
missing answer brings the form back (status 400) with a message beside the field and
the other answers kept, nothing written; whole answers are written to the CSV
(:class:`~csa_cli.tlx.form.TlxStore`, atomic) and the page says they were received. A
second submission for the same (participant, task, condition) is refused (status 409,
the first answers stay) unless the server was started with ``replace``, which lets one
submission replace them.

Requests whose ``Host`` is not this server's loopback address (a page elsewhere
reaching it through DNS rebinding) and posts from another origin are refused (403).
"""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from ..errors import CsaError
from ..files.atomic import os_reason
from .form import PAIRWISE, Answers, TlxStore, check_submission, pair_order
from .page import form_page, message_page, received_page

HOST = "127.0.0.1"
#: The largest form body taken, bytes (a whole form is under 1 kB).
MAX_BODY = 64 * 1024
_HEADERS = {
    "Cache-Control": "no-store",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    # nothing but this page's own inline style; forms post back here only
    "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'; "
    "form-action 'self'; frame-ancestors 'none'",
}


class TlxServer:
    """The page of one (participant, task, condition), served until :meth:`close`.

    Parameters
    ----------
    csv_path : path
        The study's TLX CSV (made at the first submission).
    participant, task, condition : str
    pairwise : str
        One of :data:`~csa_cli.tlx.form.PAIRWISE`: when the 15 comparisons are asked.
        ``per_participant``: on the participant's first page; later rows copy those
        choices. ``per_condition``: on the first page of each condition.
    port : int
        0 (default): a free port the OS picks (:attr:`port` tells which).
    replace : bool
        Let one submission replace answers already in the CSV.
    """

    def __init__(self, csv_path, participant: str, task: str, condition: str,
                 pairwise: str = "per_participant", port: int = 0,
                 replace: bool = False):  # fmt: skip
        if pairwise not in PAIRWISE:
            raise ValueError(f"unknown pairwise mode {pairwise!r}")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise CsaError("--port", f"expected a port 0-65535, got {port}")
        self.store = TlxStore(csv_path)
        self.who = (participant, task, condition)
        self.pairwise = pairwise
        self.replace = replace
        self.submitted = threading.Event()  # set once the answers' page is sent
        self._recorded = False  # the answers are in the CSV (the page may be on its way)
        self._submitting = threading.Lock()  # (one submission at a time)
        self.store.rows()  # a CSV csa report would refuse is refused now
        try:
            self.httpd = ThreadingHTTPServer((HOST, port), _handler(self))
        except OSError as exc:
            raise CsaError("--port", f"cannot listen on {HOST}:{port}: {os_reason(exc)}") from None
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,),
                                        daemon=True, name="csa-tlx")  # fmt: skip
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def given_pairs(self) -> dict | None:
        """Pairwise choices made before, which this row copies (None: ask them)."""
        if self.pairwise == "none":
            return None
        cond = self.who[2] if self.pairwise == "per_condition" else None
        return self.store.participant_pairs(self.who[0], cond)

    def asks_pairs(self) -> bool:
        return self.pairwise != "none" and self.given_pairs() is None

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the answers are written and the page saying so is sent (True),
        or ``timeout`` s pass (False)."""
        return self.submitted.wait(timeout)

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(5.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # the pages -------------------------------------------------------------------
    def page(self) -> tuple[int, str]:
        row = self.store.find(*self.who)
        if row is not None and not (self.replace and not self._recorded):
            return 200, received_page(*self.who, row, just_now=False)
        pairs = pair_order(*self.who) if self.asks_pairs() else None
        return 200, form_page(*self.who, pairs)

    def submit(self, form: dict) -> tuple[int, str]:
        with self._submitting:
            return self._submit(form)

    def _submit(self, form: dict) -> tuple[int, str]:
        asked = self.asks_pairs()
        answers, errors = check_submission(form, asked)
        if errors:
            pairs = pair_order(*self.who) if asked else None
            return 400, form_page(*self.who, pairs, form, errors)
        if not asked and self.pairwise != "none":
            answers = Answers(answers.ratings, self.given_pairs())
        replace = self.replace and not self._recorded
        if not self.store.add(*self.who, answers, replace=replace):
            row = self.store.find(*self.who)
            return 409, received_page(*self.who, row, just_now=False,
                                      note="This second submission was not recorded.")  # fmt: skip
        self._recorded = True
        return 200, received_page(*self.who, self.store.find(*self.who), just_now=True)


def _handler(server: TlxServer):
    class Handler(BaseHTTPRequestHandler):
        server_version = "csa-tlx"
        sys_version = ""

        def log_message(self, format, *args):  # noqa: A002 - the base class's name
            pass  # (quiet: the session's terminal is the participant's prompt)

        def _send(self, status: int, html: str) -> None:
            data = html.encode("utf-8")
            self.send_response(status)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(data)))
            for k, v in _HEADERS.items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data)

        def _allowed(self) -> bool:
            hosts = {f"{HOST}:{server.port}", f"localhost:{server.port}"}
            if self.headers.get("Host", "") not in hosts:
                self._send(403, message_page("Refused", "Open this page at " + server.url))
                return False
            return True

        def do_GET(self):  # noqa: N802 - the base class's name
            if not self._allowed():
                return
            path = urlsplit(self.path).path
            if path == "/favicon.ico":
                self.send_response(204)
                self.end_headers()
            elif path == "/":
                self._send(*server.page())
            else:
                self._send(404, message_page("Not found", "This page does not exist."))

        def do_POST(self):  # noqa: N802 - the base class's name
            if not self._allowed():
                return
            origin = self.headers.get("Origin")
            if origin not in (None, "null") and urlsplit(origin).netloc != self.headers["Host"]:
                self._send(403, message_page("Refused", "A form from another site."))
                return
            if urlsplit(self.path).path != "/submit":
                self._send(404, message_page("Not found", "This page does not exist."))
                return
            try:
                n = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                n = -1
            if not 0 <= n <= MAX_BODY:
                self._send(413, message_page("Refused", "The form is too large."))
                return
            body = self.rfile.read(n).decode("utf-8", "replace")
            form = {k: v[-1] for k, v in parse_qs(body, keep_blank_values=True).items()}
            try:
                status, html = server.submit(form)
                try:
                    self._send(status, html)
                    self.wfile.flush()
                finally:  # recorded, its page sent (or the browser gone): the wait ends
                    if status == 200:
                        server.submitted.set()
            except CsaError as exc:  # the CSV could not be written: say so, keep the form
                self._send(500, message_page("Not saved", exc.format()))

    return Handler


def open_browser(url: str) -> bool:
    """Open ``url`` in the default browser when there is a display (never without one:
    a headless machine would start a text browser in the participant's terminal)."""
    import os
    import sys
    import webbrowser

    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return False
    try:
        return webbrowser.open(url)
    except webbrowser.Error:
        return False


def serve_page(csv_path: Path, participant: str, task: str, condition: str, pairwise: str,
               port: int = 0, browser: bool = True, replace: bool = False, echo=print,
               linger: float = 1.0) -> None:  # fmt: skip
    """Serve the page until the answers are written (then ``linger`` s more, for the
    browser's last requests); Ctrl-C stops it (KeyboardInterrupt)."""
    with TlxServer(csv_path, participant, task, condition, pairwise, port, replace) as srv:
        echo(f"NASA-TLX for {participant}, task {task}, condition {condition}: {srv.url} "
             "(waiting for the answers; Ctrl-C to stop)")  # fmt: skip
        if browser:
            open_browser(srv.url)
        while not srv.wait(0.2):
            pass
        echo(f"NASA-TLX received -> {csv_path}")
        time.sleep(max(0.0, linger))
