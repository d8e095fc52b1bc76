"""The ``crowdmap`` command line.

User errors (bad files, bad options) print one line to stderr and exit with status 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from crowdmap.cli import experiment, plan, recordings, reproduce, sim
from crowdmap.errors import InputError

app = typer.Typer(
    help="Crowd-flow maps from pedestrian tracks and simulated crowds: build, score, plot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _print_version(value: bool) -> None:
    if value:
        from crowdmap import __version__

        typer.echo(f"crowdmap {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            "-V",
            callback=_print_version,
            is_eager=True,
            metavar="",
            help="Print the version and exit.",
        ),
    ] = False,
) -> None:
    """Crowd-flow maps from pedestrian tracks and simulated crowds: build, score, plot."""


for _module in (recordings, sim, experiment, plan, reproduce):
    _module.register(app)


def main() -> None:
    """Entry point of the ``crowdmap`` script."""
    # typer carries its own copy of click; its usage errors are not importable from typer
    from typer._click.exceptions import (
        BadParameter,
        MissingParameter,
        NoArgsIsHelpError,
        UsageError,
    )

    try:
        try:
            code = app(standalone_mode=False)
        except NoArgsIsHelpError as exc:
            exc.show()  # the command's help
            sys.exit(exc.exit_code)
        except UsageError as exc:  # a bad option or value: in the one error style
            hint = f"{exc.ctx.command_path} -h" if exc.ctx is not None else "crowdmap -h"
            message = exc.format_message()
            param = getattr(exc, "param", None)
            if (
                isinstance(exc, BadParameter)
                and not isinstance(exc, MissingParameter)
                and exc.message
                and param is not None
                and param.opts
            ):
                # "--option: what was wrong", as every other error names its option
                detail = exc.message.removeprefix("Value error, ")
                message = f"{param.opts[0]}: {detail[:1].lower()}{detail[1:]}"
            typer.echo(f"crowdmap: error: {message} (see {hint})", err=True)
            sys.exit(2)
        except typer.Abort:  # end of input at a prompt
            typer.echo("crowdmap: aborted", err=True)
            sys.exit(1)
        if code == 130:  # typer turns Ctrl-C into exit code 130 itself
            typer.echo("crowdmap: interrupted", err=True)
        sys.exit(code if isinstance(code, int) else 0)
    except (InputError, OSError) as exc:
        message = (
            _option_named(str(exc), sys.argv[1:])
            if isinstance(exc, InputError)
            else f"{exc.filename or ''}: {exc.strerror or exc}"
        )
        typer.echo(f"crowdmap: error: {message}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("crowdmap: interrupted", err=True)
        sys.exit(130)  # 128 + SIGINT, the shell's convention


def _option_named(message: str, args: list[str]) -> str:
    """`message` with a leading Python parameter name (``frame_rate: ...``) replaced by
    the option the user gave for it (``--frame-rate: ...``), when they gave one: the
    library names its parameters, the command line its options."""
    name, sep, rest = message.partition(": ")
    if not sep or not name.isidentifier():
        return message
    option = "--" + name.replace("_", "-")
    given = any(a == option or a.startswith(option + "=") for a in args)
    return f"{option}: {rest}" if given else message


if __name__ == "__main__":
    main()
