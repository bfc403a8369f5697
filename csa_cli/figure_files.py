"""How csa writes a figure file, for the report's figures and ``csa learn --plot`` alike:
PNG at :data:`DPI` dots per inch, SVG with its text kept as text and its element ids
salted the same on every run, PDF with TrueType fonts, and no dates in any of them
(:data:`METADATA`), so that the same figure gives the same bytes. matplotlib's own
names: nothing here imports it."""

from __future__ import annotations

#: PNG resolution, dots per inch (print quality).
DPI = 300
#: matplotlib settings that make SVG and PDF files reproducible and editable.
FILE_RC = {
    "svg.fonttype": "none",  # text stays text
    "svg.hashsalt": "csa",  # element ids the same on every run
    "pdf.fonttype": 42,  # TrueType, what publishers ask for
}
#: ``savefig(metadata=...)`` of each format: no creation dates.
METADATA = {"svg": {"Date": None}, "pdf": {"CreationDate": None}, "png": {}}
