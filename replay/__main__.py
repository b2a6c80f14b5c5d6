"""``python -m replay`` is the ``canopycorr`` command."""

from replay.cli import entry

entry()
