"""Victoria Park: is iSAM2's worst stretch (t ≈ 1286-1329 s) a wrong loop closure? (issue 7)

iSAM2 (``bench_realworld.CONFIGS``, NN front end) at the loader's joint laser calibration puts
~37 % of its squared GPS error into one stretch at the top of the map, with NN and JCBB alike,
where the EKF's error is 2.8-3.9 m. A smoother spreads a wrong association over the whole loop,
so the test is counterfactual, with the front end's ids held fixed:

1. batch SAM on the iSAM2 run's ids (the baseline; ``bench_realworld.SAM_EXTRA`` start);
2. every landmark observed in the stretch (± ``--margin`` s) that was first seen more than
   ``--revisit`` s before it, i.e. every loop closure the stretch makes: its observations inside
   the stretch are given a new id (the closure broken, nothing else changed) and SAM solved again;
   first all of them at once (a group of closures wrong together), then one at a time.

Per landmark: first and last sighting, observations inside the stretch, and the error of the
re-solved estimate against the cleaned GPS (whole run and inside the stretch). A closure whose
removal takes the stretch's error away is the suspect. A diagnostic: the GPS scores it and
chooses nothing in any estimator.

Run: ``/work/venv/bin/python benchmarks/bench_victoria_stretch.py [--start 1286 --end 1329]
[--margin 20] [--revisit 60] [--tag T]``; writes ``benchmarks/results/victoria-stretch-<date>[-T]``
``.md`` and ``.json`` after every solve.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from slamkit.evaluation import evaluate
from slamkit.smoothing import Isam2Config, isam2, sam
from slamkit.smoothing.frontend import associations, with_associations
from slamkit.types import Estimate, Log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_realworld import (
    CONFIGS,
    OUT,
    md_table,
    revision,
    sam_on_ids_config,
    steering_note,
    victoria_log,
)


def scores(est: Estimate, log: Log, t0: float, t1: float) -> dict[str, float]:
    s = evaluate(est, log).series
    assert s is not None
    inside = (s.times >= t0) & (s.times <= t1)
    return {"ate_rmse": float(np.sqrt(np.mean(s.ate**2))),
            "stretch_rmse": float(np.sqrt(np.mean(s.ate[inside] ** 2))),
            "stretch_max": float(s.ate[inside].max())}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=float, default=1286.0)
    ap.add_argument("--end", type=float, default=1329.0)
    ap.add_argument("--margin", type=float, default=20.0)
    ap.add_argument("--revisit", type=float, default=60.0)
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    log = victoria_log("laser", "laser")
    path = OUT / f"victoria-stretch-{_dt.date.today().isoformat()}" \
        f"{'-' + args.tag if args.tag else ''}"  # fmt: skip
    cmd = "/work/venv/bin/python benchmarks/bench_victoria_stretch.py " + " ".join(sys.argv[1:])
    header = {"command": cmd, "date": _dt.datetime.now().isoformat(timespec="seconds"),
              "revision": revision(), "note": steering_note(log),
              "stretch_s": [args.start, args.end], "margin_s": args.margin,
              "revisit_s": args.revisit, "settings": CONFIGS["victoria-park"]}  # fmt: skip
    rows: list[dict[str, Any]] = []

    def write() -> None:
        path.with_suffix(".json").write_text(json.dumps({**header, "rows": rows}, indent=1))
        path.with_suffix(".md").write_text(markdown(header, rows))

    t = time.perf_counter()
    est0 = isam2(log, Isam2Config(**CONFIGS["victoria-park"]))
    ids = associations(est0)
    rows.append({"case": "isam2 (its own ids)", **scores(est0, log, args.start, args.end),
                 "wall_s": time.perf_counter() - t})  # fmt: skip
    scfg = sam_on_ids_config("victoria-park")
    t = time.perf_counter()
    base = sam(with_associations(log, ids), scfg)
    rows.append({"case": "sam on those ids", **scores(base, log, args.start, args.end),
                 "wall_s": time.perf_counter() - t})  # fmt: skip
    write()
    times = log.measurements.time
    lo, hi = args.start - args.margin, args.end + args.margin
    near = (times >= lo) & (times <= hi) & (ids >= 0)
    fresh = int(ids.max()) + 1
    first_seen = {int(j): float(times[ids == j].min()) for j in np.unique(ids[near])}
    closing = [j for j, t0 in first_seen.items() if t0 <= lo - args.revisit]  # loop closures
    every = ids.copy()
    for n, lid in enumerate(closing):  # all at once: a group of closures wrong together
        every[(ids == lid) & near] = fresh + n
    t = time.perf_counter()
    est = sam(with_associations(log, every), scfg)
    rows.append({"case": f"all {len(closing)} closures split", "obs_inside":
                 int(np.isin(ids[near], closing).sum()), **scores(est, log, args.start, args.end),
                 "wall_s": time.perf_counter() - t})  # fmt: skip
    write()
    for lid in closing:
        rows_l = ids == lid
        first, last = float(times[rows_l].min()), float(times[rows_l].max())
        split = ids.copy()
        split[rows_l & near] = fresh
        t = time.perf_counter()
        est = sam(with_associations(log, split), scfg)
        rows.append({"case": f"l{int(lid)} split", "landmark": int(lid), "first_seen_s": first,
                     "last_seen_s": last, "obs_inside": int((rows_l & near).sum()),
                     "obs_total": int(rows_l.sum()), **scores(est, log, args.start, args.end),
                     "wall_s": time.perf_counter() - t})  # fmt: skip
        print(rows[-1]["case"], f"{rows[-1]['stretch_rmse']:.2f} m", flush=True)
        write()
    print(path.with_suffix(".md").read_text())


def markdown(header: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    cols = ["case", "first_seen_s", "last_seen_s", "obs_inside", "obs_total", "ate_rmse",
            "stretch_rmse", "stretch_max", "wall_s"]  # fmt: skip
    a, b = header["stretch_s"]
    lines = ["# Victoria Park: iSAM2's worst stretch and the loop closures it makes", "",
             f"Command: `{header['command']}`  ",
             f"Date: {header['date']}; code revision {header['revision']}; shared 2-core machine.",
             "", header["note"], "",
             f"Stretch {a:g}-{b:g} s; landmarks observed within ±{header['margin_s']:g} s of it "
             f"and first seen more than {header['revisit_s']:g} s before: their observations "
             "there get a new id, SAM re-solved (ids otherwise the iSAM2 run's). Errors in m "
             "against the cleaned GPS, SE(2)-aligned on the whole run; `stretch_*` over the "
             "stretch's fixes.", "",
             *md_table(cols, rows, digits=2), ""]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
