"""``twin``: the project's command line (``scripts/twin``).

Each subcommand lives in its own module and registers itself through ``add_parser``;
this module only dispatches and turns the cores' ``ValueError`` subclasses into a
one-line message and exit code 2 (no traceback for bad input).
"""

import argparse
import importlib
import sys

# Subcommand modules, in --help order. Each defines ``add_parser(subparsers)`` that sets
# ``func(args) -> int`` as the parser default.
_COMMANDS = (
    'twin_analysis.commands.description',
    'twin_analysis.commands.graph',
    'twin_analysis.commands.bag',
    'twin_analysis.commands.view',
    'twin_analysis.commands.foxglove',
    'twin_analysis.commands.goal',
    'twin_analysis.commands.sweep',
    'twin_analysis.commands.experiment',
    'twin_analysis.commands.control',
    'twin_analysis.commands.bench',
    'fe_params.cli.fe',
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='twin', description=__doc__.split('\n')[0])
    subparsers = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for module in _COMMANDS:
        importlib.import_module(module).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    from twin_common.dds import use_dds_env

    use_dds_env()  # loopback-only DDS for this process and every one it starts
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:  # the cores' validation errors (ParamsError, ...)
        print(f'twin {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `twin ... | head`: the reader went away; not an error of ours
        sys.stderr.close()
        return 141
    except OSError as exc:  # a file the user named: missing, unwritable, a directory...
        if exc.filename is None:
            raise
        print(
            f'twin {args.command}: error: {exc.filename}: {exc.strerror or exc}', file=sys.stderr
        )
        return 2


if __name__ == '__main__':
    sys.exit(main())
