"""Core-seconds per pose that a full self-supervised generation should cost, from a generation store's view counts.

Reads a generation store (default results/models/ssl/gen, the committed 2 x 1000 poses) and prints the new views per
pose of the first pose of each scene (object, stable pose, yaw) by pose number, which always runs on a fresh scene
(the generator runs a scene's poses in pose-number order), of the later poses (which may have shared their scene's
views, depending on the code that generated them), and the first poses' mean weighted by the share of each stable
pose in the store. With `--ms-per-view` (seconds per pose / new views per pose of a one-core sample, e.g. from
benchmarks/ssl_generator.py --json) and `--sharing` (a pose's time with scene sharing / alone, e.g. from
`--sample-scenes N --alone`), it also prints the projected core-seconds per pose. With `--poses N` it prints the
same views for pose numbers 0..N-1 only (how far a sample lies from the whole set).

Usage: python benchmarks/ssl_projection.py [STORE] [--ms-per-view 37.7,38.3] [--sharing 0.72] [--poses N]
"""
from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("store", nargs="?", default="results/models/ssl/gen")
    ap.add_argument("--ms-per-view", default="", help="comma-separated ms per view to project with")
    ap.add_argument("--sharing", type=float, default=None,
                    help="the full set's time with scene sharing / alone (e.g. 0.72; not the later poses' ratio)")
    ap.add_argument("--poses", type=int, default=0, help="also: pose numbers 0..N-1 only")
    a = ap.parse_args()
    try:
        rates = [float(x) for x in a.ms_per_view.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"--ms-per-view takes comma-separated numbers (ms), got {a.ms_per_view!r}") from None
    if a.sharing is not None and not rates:
        raise SystemExit("--sharing needs --ms-per-view (the time per view to project with)")
    if a.sharing is not None and not 0 < a.sharing <= 1:
        raise SystemExit(f"--sharing is a factor in (0, 1], got {a.sharing}")
    if not Path(a.store).is_dir():
        raise SystemExit(f"no generation store at {a.store}: give the folder that `python -m avlib train ssl` "
                         "wrote (<out>/gen)")
    from avlib.study.store import load_results

    r = load_results(a.store)
    if not len(r) or "n_views" not in r:
        raise SystemExit(f"{a.store} holds no generated poses with view counts")
    r = r[r["error"].fillna("").astype(str) == ""].sort_values("pose_number", kind="stable")
    scene = list(zip(r["object"], r["pose_index"], r["yaw_deg"].round(6)))
    r = r.assign(scene=scene)
    r = r.assign(first=~r.duplicated("scene"))
    first, later = r[r["first"]], r[~r["first"]]
    by_pose = first.groupby(["object", "pose_index"])["n_views"].mean()
    weight = r.groupby(["object", "pose_index"]).size()
    weighted = float((by_pose * weight).sum() / weight[by_pose.index].sum())
    print(f"{a.store}: {len(r)} poses, {len(first)} scenes")
    print(f"  first poses: {first['n_views'].mean():.1f} new views per pose on average "
          f"({weighted:.1f} weighted by stable pose)")
    if len(later):
        print(f"  later poses: {later['n_views'].mean():.1f} (as stored: shared or not, by the code that made them)")
    if a.poses > 0:
        s = r[r["pose_number"] < a.poses]
        if len(s) == 0:
            raise SystemExit(f"{a.store} holds no pose numbers below {a.poses}")
        print(f"  pose numbers 0..{a.poses - 1}: {len(s)} poses, {s['n_views'].mean():.1f} new views per pose, "
              f"{int(s['n_views'].sum())} in all")
    for ms in rates:
        alone = weighted * ms / 1e3
        line = f"  at {ms:.1f} ms per view: {alone:.2f} s per pose alone"
        if a.sharing is not None:
            line += f", x {a.sharing} = {alone * a.sharing:.2f} core-seconds per pose with scene sharing"
        print(line)


if __name__ == "__main__":
    main()
