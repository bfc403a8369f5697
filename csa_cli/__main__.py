"""``python -m csa_cli``: the ``csa`` command."""

from .cli import run

run()
