"""`auvrig replay` speed: a 70 s run at 100 Hz (paper-pool, 7001 ticks) replayed.

Two logs of the same run, each replayed ``--repeat`` times, medians reported:

- ``whole``: the offline run's log, re-simulated whole (every signal recomputed);
- ``drivers``: a run with drivers, its controller fed the recorded driver values of
  every tick (``/inputs``). It is made here from the offline run, the controller's
  inputs of every tick recorded as a target's drivers record them, so no 70 s of real
  time is spent making it; its replay is the path a pulled driver run takes.

The replay's time is all of it: the log read, the model built and run, the comparison
(and digests). Goal (issue 27): under 1 s on this 2-core machine; the figures say the
ratio to it.

    python benchmarks/replay_speed.py [--seconds 70] [--repeat 5] [--json FILE|-]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from _report import emit, parser

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GOAL_S = 1.0


def driver_log(whole: Path, out: Path) -> Path:
    """The run of ``whole`` as a run with drivers logs it: the controller's inputs of every
    tick in ``/inputs``, the controller's side digested."""
    from auvrig.host.replay import _model_for
    from auvrig.shared.model import Engine
    from auvrig.shared.runlog import RunLogWriter, read_run
    from auvrig.target.replay import param_timeline, run_replay

    log = read_run(whole)
    spec = _model_for(log, None, [])
    _, changes = param_timeline(log)
    ctrl = Engine(spec, side="controller")
    n = int(log.tick[-1]) + 1
    taps = run_replay(spec, 0, n, changes, [], tap=ctrl.boundary_in).tapped
    names = list(log.signals)
    w = RunLogWriter(out, names, spec.signal_units, spec.source_text,
                     {k: v for k, v in log.metadata.items() if k != "auvrig.replay"},
                     inputs=taps.names, digest_signals=[s for s in names if s in ctrl.known])
    run_replay(spec, 0, n, changes, names, side="controller", feed=taps, writer=w)
    w.close()
    return out


def main() -> None:
    ap = parser(__doc__, seconds=70.0, repeat=5)
    args = ap.parse_args()
    from auvrig.host.replay import replay
    from auvrig.shared.model import load_model
    from auvrig.target.offline import run_offline

    fig: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        whole = Path(tmp) / "whole.mcap"
        run_offline(load_model("paper-pool"), args.seconds, seed=0, out=whole)
        drivers = driver_log(whole, Path(tmp) / "drivers.mcap")
        for name, path in (("whole", whole), ("drivers", drivers)):
            walls, res = [], None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                res = replay(path)
                walls.append(time.perf_counter() - t0)
            assert res.identical, res.lines()
            med = statistics.median(walls)
            fig[f"{name}_ticks"] = res.ticks
            fig[f"{name}_identical"] = res.identical
            fig[f"{name}_bit_for_bit"] = res.bit_for_bit
            fig[f"{name}_median_s"] = round(med, 3)
            fig[f"{name}_us_per_tick"] = round(med / res.ticks * 1e6, 1)
            fig[f"{name}_of_goal"] = round(med / GOAL_S, 3)
    fig["goal_s"] = GOAL_S
    emit(fig, args.json_out)


if __name__ == "__main__":
    main()
