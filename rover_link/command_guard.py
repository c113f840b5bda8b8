"""The last line of every command: an error it did not expect is one line and exit 1, never a
Python traceback on the operator's terminal or in the journal (issue 13).

Each reader refuses bad input itself (exit 2, naming the file and key); this
guard is only for what slipped past them, so its line says it is a bug and
what raised it. Shared by the three packages' ``__main__`` (companion and
emulator may import rover_link; rover_link ships to the rover on its own).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

EXIT_FAILED = 1
EXIT_INTERRUPTED = 130


def one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def guarded(prog: str, command: Callable[[], int | None]) -> int:
    """Run ``command``; its exit status, or 1 with one line on stderr if it raised."""
    try:
        status = command()
    except SystemExit as done:
        if done.code is None or isinstance(done.code, int):
            return done.code or 0
        print(f"{prog}: {done.code}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except OSError as error:  # an output that cannot be written, a device that went away
        print(f"{prog}: {one_line(error)}", file=sys.stderr)
        return EXIT_FAILED
    except (Exception, RecursionError, MemoryError) as error:
        print(
            f"{prog}: internal error (a bug, please report this line): {one_line(error)}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return status or 0
