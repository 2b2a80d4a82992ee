"""The second process of ``reproduce(..., jobs=2)``: computes the parts of the figures
that are not meta-learning figures (and, for the report, the ablation's) into the same
output folder, while the first process computes the meta-learning figures.

Started by `uavmeta.reproduce.reproduce` as ``python -m uavmeta.reproduce.worker JOB``
with JOB a JSON object: names, out, budget (the `Budget` fields), seeds, resume,
ablation, command, parent (the first process's pid). It writes ``parts/worker.json``
(the parts it computed) and exits 0; a part it could not make is left to the first
process, which computes it (resuming a run part it started and left running or
interrupted) or refuses it with the usual messages. It stops with the
first process: Linux delivers SIGTERM to it when its parent exits (``PR_SET_PDEATHSIG``),
and SIGTERM, like Ctrl-C, checkpoints its running part.
"""

from __future__ import annotations

import json
import os
import sys


def _die_with_parent(parent: int) -> None:
    """Ask Linux for SIGTERM when the parent process exits; exit now if it is gone."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent stops it on the way out
        pass
    if os.getppid() != parent:
        sys.exit(143)


def main(job: dict) -> None:
    """Compute the parts of ``job["names"]`` (and of the ablation): the figures' data,
    not their drawings, which the first process makes from the parts."""
    from uavmeta._io import write_json_atomic
    from uavmeta.reproduce import Budget, ablation
    from uavmeta.reproduce.figures import FIGURES
    from uavmeta.reproduce.parts import Store
    from uavmeta.reproduce.recipes import Context

    _die_with_parent(int(job["parent"]))
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in job["budget"].items()}
    store = Store(
        job["out"],
        resume=job["resume"],
        resume_command=job["command"] + " --resume",
        progress=False,
    )
    ctx = Context(store, Budget(**fields), tuple(job["seeds"]))
    for name in job["names"]:
        FIGURES[name][1](ctx)
        print(f"worker: parts of {name} done", flush=True)
    if job["ablation"]:
        ablation(ctx)
        print("worker: parts of the ablation done", flush=True)
    write_json_atomic({"ran": list(store.ran)}, os.path.join(job["out"], "parts", "worker.json"))


if __name__ == "__main__":
    from uavmeta._terminal import mark_command_line

    mark_command_line()  # a process of its own: a stop saves the part, then ends it
    main(json.loads(sys.argv[1]))
