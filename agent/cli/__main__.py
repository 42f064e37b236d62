"""``python -m agent.cli`` is the ``tam`` command."""

from agent.cli.main import run

run()
