"""How a benchmark script ends on Ctrl-C (one line on stderr and exit status 130) or when
its reader goes away (``... --markdown | head``: quietly), not with a traceback."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable


def run_script(main: Callable[[], object], name: str, resumable: bool = False) -> None:
    """Call ``main()``. On Ctrl-C print ``NAME: interrupted`` with what was kept and exit
    130. resumable: the script saves each finished row (``--resume`` goes on from them);
    otherwise it only times and prints, so nothing is lost. Results files are written
    atomically (`_learning.save_results`), so skipping the interpreter's clean-up loses
    nothing."""
    try:
        main()
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader closed the pipe: what it wanted is printed. Point stdout at devnull
        # so that the interpreter's own flush at exit does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)
    except KeyboardInterrupt:
        kept = (
            "the rows already written are kept; rerun with --resume to go on"
            if resumable
            else "it writes nothing, so nothing is lost"
        )
        print(f"{name}: interrupted; {kept}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        # Not sys.exit: XLA's threads may still be running the interrupted program, and
        # tearing the interpreter down under them can crash (seen: SIGSEGV at exit).
        os._exit(130)
