"""Driver overhead: per-tick cost of read plus write for the full simulated driver set.

The ``sim-pool`` set (sim-pc104 with two outputs, one analog input and two
counters; the serial compass on a pty; the analog altimeter) against the
``paper-pool`` model. Reports the median per-tick time of ``DriverIO.read`` +
``DriverIO.write``, with and without the virtual vehicle's own stepping
(sense/act, which is the simulated plant, not driver cost), as a share of a
1 kHz tick (1000 us).

    python benchmarks/driver_overhead.py [--ticks 5000] [--json FILE|-]
"""

from __future__ import annotations

import statistics
import sys
import time
import tomllib
from importlib import resources

from _report import parser, write_json

from auvrig.shared.model import Engine, load_model
from auvrig.target.io import DriverIO


def main(argv=None) -> int:
    ap = parser(__doc__, ticks=5000)
    args = ap.parse_args(argv)
    cfg = tomllib.loads(resources.files("auvrig.target.configs")
                        .joinpath("sim-pool.toml").read_text())
    spec = load_model("paper-pool")
    ctrl = Engine(spec, side="controller")
    io = DriverIO(spec, ctrl, cfg["driver"], cfg["channel"])
    io.open()
    io.start()
    veh = io.vehicle
    total, plant = [], []
    clock = time.perf_counter_ns
    for _ in range(args.ticks):
        t0 = clock()
        io.read(0, 0)
        t1 = clock()
        ctrl.step()
        t2 = clock()
        io.write(0, 0)
        t3 = clock()
        total.append((t1 - t0 + t3 - t2) / 1000.0)
        # The plant's share: the same vehicle stepped once more, alone (it advances
        # two ticks per round; its cost does not depend on that).
        s0 = clock()
        veh.engine.sense()
        veh.engine.act()
        plant.append((clock() - s0) / 1000.0)
    io.stop()
    io.close()
    med_total, med_plant = statistics.median(total), statistics.median(plant)
    drivers_only = max(0.0, med_total - med_plant)
    result = {"ticks": args.ticks, "read_write_us": med_total, "vehicle_us": med_plant,
              "drivers_only_us": drivers_only,
              "share_of_1khz_tick": drivers_only / 1000.0,
              "share_with_vehicle": med_total / 1000.0}
    print(f"read + write, full sim driver set : {med_total:6.1f} us per tick "
          f"({100 * med_total / 1000:.1f} % of a 1 kHz tick, virtual vehicle included)")
    print(f"  of which the virtual vehicle    : {med_plant:6.1f} us")
    print(f"  drivers alone                   : {drivers_only:6.1f} us "
          f"({100 * drivers_only / 1000:.1f} % of a 1 kHz tick)")
    write_json(result, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
