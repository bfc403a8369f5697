"""The NASA-TLX page: one self-contained HTML document (inline CSS, no script, no
external request), rendered by the server for the form, the form with messages beside
the wrong fields, and the page that says the answers were received.

The form is a plain HTML form posted to ``/submit``: it works without JavaScript, and
the server's checks (:func:`csa_cli.tlx.form.check_submission`) decide what is taken.
Each scale is a row of 21 marks (0 to 100 in steps of 5), none chosen at first, so a
scale left out is seen as missing rather than taken as a default.
"""

from __future__ import annotations

from html import escape

from ..report.tlx import PAIR_COLUMNS, PAIRS, SCALES
from .form import MARKS, SCALE_TEXT

_CSS = """
body{font-family:system-ui,sans-serif;max-width:52rem;margin:1.5rem auto;padding:0 1rem;
color:#111;line-height:1.4}
h1{font-size:1.4rem}h2{font-size:1.1rem;margin:.2rem 0}
.who{color:#444}.scale,.pair{border:1px solid #ccc;border-radius:6px;padding:.7rem;
margin:.8rem 0}.bad{border-color:#b00;background:#fff5f5}
.err{color:#b00;font-weight:600;margin:.3rem 0}
.marks{display:flex;justify-content:space-between;margin-top:.4rem}
.marks label{display:flex;flex-direction:column;align-items:center;font-size:.7rem;
width:2.2rem}.ends{display:flex;justify-content:space-between;font-size:.85rem}
.pair label{display:inline-block;margin-right:2rem;padding:.3rem .6rem;
border:1px solid #999;border-radius:4px}
button{font-size:1.1rem;padding:.5rem 1.5rem;margin:1rem 0}
.ok{border:2px solid #070;border-radius:6px;padding:1rem;background:#f3fff3}
table{border-collapse:collapse}td,th{padding:.2rem .6rem;border-bottom:1px solid #ddd;
text-align:left}
"""


def _doc(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{escape(title)}</title><style>{_CSS}</style></head>"
        f"<body>{body}</body></html>\n"
    )


def _who(participant: str, task: str, condition: str) -> str:
    return (f"<p class='who'>Participant <b id='participant'>{escape(participant)}</b>, "
            f"task <b id='task'>{escape(task)}</b>, condition "
            f"<b id='condition'>{escape(condition)}</b></p>")  # fmt: skip


def form_page(participant: str, task: str, condition: str, pairs: list | None,
              values: dict | None = None, errors: dict | None = None) -> str:  # fmt: skip
    """The questionnaire.

    Parameters
    ----------
    participant, task, condition : str
    pairs : list of (str, str) or None
        The pairwise comparisons in the order (and sides) to show them
        (:func:`~csa_cli.tlx.form.pair_order`); None: none asked.
    values : dict, optional
        The form as submitted (field -> value): kept when the page comes back with
        messages, so nothing answered is lost.
    errors : dict, optional
        Field -> message, shown beside the field.
    """
    values, errors = values or {}, errors or {}
    out = ["<h1>NASA Task Load Index</h1>", _who(participant, task, condition)]
    if errors:
        out.append(f"<p class='err' id='errors' role='alert'>{len(errors)} answer(s) "
                   "missing or not valid: see the messages below.</p>")  # fmt: skip
    out.append("<form method='post' action='/submit'>")
    out.append("<p>Rate the task you have just done on each of the six scales: choose "
               "one of the 21 marks of each scale.</p>")  # fmt: skip
    for s in SCALES:
        key = f"rating_{s}"
        title, question, lo, hi = SCALE_TEXT[s]
        bad = key in errors
        out.append(f"<fieldset class='scale{' bad' if bad else ''}' id='{key}'>"
                   f"<legend><h2>{title}</h2></legend><div>{escape(question)}</div>")  # fmt: skip
        if bad:
            out.append(f"<p class='err' id='{key}-error'>{escape(errors[key])}</p>")
        out.append("<div class='marks'>")
        for m in MARKS:
            checked = " checked" if values.get(key) == str(m) else ""
            shown = str(m) if m % 25 == 0 else "&nbsp;"
            out.append(f"<label><input type='radio' name='{key}' id='{key}-{m}' value='{m}'"
                       f" aria-label='{title} {m}'{checked}>{shown}</label>")  # fmt: skip
        out.append(f"</div><div class='ends'><span>{lo}</span><span>{hi}</span></div>"
                   "</fieldset>")  # fmt: skip
    if pairs:
        out.append("<h1>Sources of workload</h1><p>For each pair, choose the one that was "
                   "the more important contributor to the workload of the task.</p>")  # fmt: skip
        cols = dict(zip(PAIRS, PAIR_COLUMNS, strict=True))
        for a, b in pairs:
            col = cols[(a, b)] if (a, b) in cols else cols[(b, a)]
            bad = col in errors
            out.append(f"<fieldset class='pair{' bad' if bad else ''}' id='{col}'>")
            if bad:
                out.append(f"<p class='err' id='{col}-error'>{escape(errors[col])}</p>")
            for s in (a, b):
                checked = " checked" if values.get(col) == s else ""
                out.append(f"<label><input type='radio' name='{col}' id='{col}-{s}' "
                           f"value='{s}'{checked}> {SCALE_TEXT[s][0]}</label>")  # fmt: skip
            out.append("</fieldset>")
    out.append("<button type='submit' id='submit'>Submit</button></form>")
    return _doc("NASA-TLX", "".join(out))


def received_page(participant: str, task: str, condition: str, row: dict,
                  just_now: bool, note: str = "") -> str:  # fmt: skip
    """The page after a submission (or on any later visit): what was recorded."""
    head = "Thank you: your answers were received and saved."
    if not just_now:
        head = "Your answers for this task were already received and saved."
    cells = "".join(f"<tr><th>{SCALE_TEXT[s][0]}</th><td id='value-{s}'>{escape(row[s])}"
                    "</td></tr>" for s in SCALES)  # fmt: skip
    extra = f"<p>{escape(note)}</p>" if note else ""
    body = (f"<h1>NASA Task Load Index</h1>{_who(participant, task, condition)}"
            f"<div class='ok' id='received'><p>{head}</p>{extra}"
            "<p>You may close this page.</p></div>"
            f"<table>{cells}</table>")  # fmt: skip
    return _doc("NASA-TLX: received", body)


def message_page(title: str, text: str) -> str:
    """A short page for a refused request."""
    return _doc(title, f"<h1>{escape(title)}</h1><p class='err'>{escape(text)}</p>")
