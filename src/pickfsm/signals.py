"""SIGINT, SIGTERM and SIGHUP as a cell controller must take them: a safe stop.

`timeout`, systemd and docker stop a process with SIGTERM; a closed terminal
sends SIGHUP; Ctrl-C is SIGINT. All three are handled alike:

- while a mission runs (`attach`), the first signal asks it to stop before its
  next tick: the machine aborts through the chart (the arm is stopped, every
  exit action runs), and then every output is written;
- a second signal while the mission stops is noted and changes nothing (the
  stop is under way; SIGKILL is the way to end a process at once);
- before a mission runs (start-up), `Interrupted` is raised at once; the
  command catches it and exits 128 + the signal number (130 for Ctrl-C,
  143 for SIGTERM, 129 for SIGHUP), without a traceback;
- while outputs are being written (`finalising`), signals are noted and
  otherwise ignored, so no file is left half written; once the command is
  done they are ignored (`hold`) while the process exits.

`Interrupted` derives from BaseException, like KeyboardInterrupt, so that no
`except Exception` on the way swallows it (nor click's handling of Ctrl-C).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType

NAMES: dict[int, str] = {
    signal.SIGINT: "SIGINT (Ctrl-C)",
    signal.SIGTERM: "SIGTERM",
    **({signal.SIGHUP: "SIGHUP"} if hasattr(signal, "SIGHUP") else {}),
}


class Interrupted(BaseException):
    """A stop signal arrived where no safe stop was pending."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"stopped by {NAMES.get(signum, signum)}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopSignals:
    """The process's handler of the stop signals (one per process: `install()`)."""

    _installed: StopSignals | None = None

    def __init__(self) -> None:
        self.received: int | None = None
        self.finalising = False
        self._count = 0
        self._stop: Callable[[str, str], None] | None = None

    @classmethod
    def install(cls) -> StopSignals:
        """The handler, installed on first use (only the main thread can install one)."""
        if cls._installed is None:
            handler = cls()
            if threading.current_thread() is threading.main_thread():
                for signum in NAMES:
                    signal.signal(signum, handler._handle)
            cls._installed = handler
        return cls._installed

    @classmethod
    def is_installed(cls) -> bool:
        return cls._installed is not None

    @classmethod
    def uninstall(cls) -> None:
        """Back to Python's defaults (tests, embedding applications)."""
        if cls._installed is not None and threading.current_thread() is threading.main_thread():
            for signum in NAMES:
                signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)
        cls._installed = None

    @staticmethod
    def hold() -> None:
        """Ignore every stop signal from now on: called once the command is done, so that a
        late signal cannot kill the interpreter while it tears down (Python puts the default
        handlers back then, and any of the libraries' threads may take the signal) and turn a
        safe stop into a death by signal. Python leaves ignored signals ignored."""
        if threading.current_thread() is threading.main_thread():
            for signum in NAMES:
                signal.signal(signum, signal.SIG_IGN)

    def reset(self) -> StopSignals:
        """Forget earlier signals (a new command in the same process)."""
        self.received, self.finalising, self._count, self._stop = None, False, 0, None
        return self

    def attach(self, stop: Callable[[str, str], None]) -> None:
        """From now on the first signal calls stop(reason, event) instead of raising."""
        self._stop = stop
        if self.received is not None:  # arrived while the run was being set up
            raise Interrupted(self.received)

    def detach(self) -> None:
        self._stop = None

    @property
    def exit_code(self) -> int | None:
        return None if self.received is None else 128 + self.received

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self._count += 1
        if self.received is None:
            self.received = signum
        if self.finalising:
            return
        if self._stop is not None:
            # The first asks the run to stop; later ones are noted: raising in the middle of the
            # safe stop could cut a log record or an exit hook short (a SIGTERM 5 ms after another).
            if self._count == 1:
                self._stop(f"stopped by {NAMES.get(signum, signum)}", "interrupt")
            return
        raise Interrupted(signum)
