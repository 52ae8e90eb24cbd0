"""``python -m smric_cli``: the ``smric`` command of this very installation (used by ``smric bench sim``
to time the checkout it belongs to, whatever ``smric`` comes first on the PATH)."""

from smric_cli.cli.main import cli

if __name__ == "__main__":
    cli(prog_name="smric")
