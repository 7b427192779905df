"""The `pickfsm` console command: the stop signals are handled before anything else loads.

A SIGTERM or a Ctrl-C while the libraries are still importing exits 128 + N
with one line, like one that arrives later (`pickfsm.signals`).
"""

from __future__ import annotations

import sys

from pickfsm.signals import Interrupted, StopSignals


def main() -> None:
    StopSignals.install()
    try:
        from pickfsm.cli import main as cli

        cli()
    except Interrupted as exc:
        print(f"interrupted: {exc}; nothing was left running", file=sys.stderr)
        sys.exit(exc.exit_code)
    finally:
        StopSignals.hold()  # done: the exit status is ours, whatever arrives during teardown


if __name__ == "__main__":  # pragma: no cover
    main()
