"""The `bridgescan` command line. Each stage's commands live in bridgescan/commands/<stage>.py
and import their heavy dependencies inside the command, so `bridgescan --help` starts fast."""

from __future__ import annotations

import importlib

import typer

from bridgescan.commands import COMMAND_MODULES

app = typer.Typer(
    name="bridgescan",
    help="UAV inspection of concrete structures: plan, fly, estimate the path, detect, register, review.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


@app.command()
def version() -> None:
    """Print the bridgescan version."""
    from bridgescan import __version__

    typer.echo(__version__)


for _module in COMMAND_MODULES:
    importlib.import_module(f"bridgescan.commands.{_module}").register(app)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
