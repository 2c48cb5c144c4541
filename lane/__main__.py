"""``python -m lane COMMAND ...``: each command lives in the module that owns it."""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> module exposing ``register(subparsers)``; each registered parser sets
# ``func(args) -> int``. Modules are imported lazily so ``--help`` stays fast.
COMMAND_MODULES = ("lane.evaluate", "lane.cli")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lane", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:  # user mistakes: one clear line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
