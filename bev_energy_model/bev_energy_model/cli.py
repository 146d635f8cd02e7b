"""``bev``: the bev-energy command-line tool.

Each sub-command lives in ``bev_energy_model.commands.<name>`` and provides ``register(sub)``,
which adds its parser and sets ``func``.  Modules are imported lazily by name so that
``bev --help`` stays fast and a command that needs ROS does not load it for the others.
"""

import argparse
import importlib
import sys

from bev_energy_model import __version__

# sub-command name -> module in bev_energy_model.commands
COMMANDS = {
    'simulate': 'simulate',
    'run': 'run',
    'replay': 'replay',
    'bag': 'bag',
    'import-tum': 'import_tum',
    'report': 'report',
    'forecast': 'forecast',
    'route': 'route',
    'fleet': 'fleet',
}


def build_parser():
    parser = argparse.ArgumentParser(
        prog='bev',
        description=(
            'bev-energy: energy use, SOC and remaining range of a battery electric vehicle.'
        ),
    )
    parser.add_argument('--version', action='version', version=f'bev-energy {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, module in COMMANDS.items():
        try:
            mod = importlib.import_module(f'bev_energy_model.commands.{module}')
        except ImportError as exc:  # a command whose optional dependency is missing
            p = sub.add_parser(name, help=f'(unavailable: {exc})')
            p.set_defaults(func=lambda args, _e=exc: _unavailable(_e))
            continue
        mod.register(sub)
    return parser


def _unavailable(exc):
    print(f'bev: error: this command is unavailable here: {exc}', file=sys.stderr)
    return 2


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return 0
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (`bev bag info BAG | head`): stop quietly, as Unix tools do;
        # point stdout at devnull so that the interpreter's final flush does not fail again
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == '__main__':
    sys.exit(main())
