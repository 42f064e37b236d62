"""``python -m agent.cli`` is the ``tam`` command."""

from agent.cli.main import run

if __name__ == "__main__":  # not when a spawned child process re-imports the main module
    run()
