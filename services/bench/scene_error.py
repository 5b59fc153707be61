"""Vision-vs-truth error of tracking's scene estimate over perturbed worlds (the planner's safety margin).

`python -m services.bench.scene_error [--worlds N] [--seed S] [--json]`: calibrates the 640 x 480 stereo
rig once from the twin's checkerboard (as tracking does at first start), then for each perturbed world
(services.bench.placing.perturbed) renders one stereo pair of the staged world, estimates the scene
exactly as tracking does (services.vision.pipeline.scene_from_frame, the default Apparatus) and compares
every coordinate the planner uses with the scenario's truth: the deck's front and back (x), the pillars'
inner faces (y), the bar's underside and top (z), each target's footprint centre (x, y) and surface (z),
the object's centre (x, y) and its measured size (services.vision.scene.fit_box), and whether the bar
was seen as it is (`bar_wrong` counts the worlds where not). One JSON line per world on stderr, the
summary on stdout.

Measured (07:58 UTC, 2-core machine shared with seven other sessions; 24 worlds, seed 1): see
planner/workspace.py (SCENE_ERRORS, PERCEPTION_MARGINS) and the issue's closing note. With the marker
fit (services.vision.scene.fit_marker; 16:30 UTC, load 8, the same 24 worlds): deck 0.9 mm, bar 1.7 mm,
pillars 2.2 mm, target footprints 4.3 mm, target surfaces 4.4 mm worst (furniture p95 2.3 mm, max 4.4 mm;
before it: 1.7, 2.1, 4.6, 6.8, 6.8 mm, p95 3.4 mm).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

FURNITURE = ("deck_front", "deck_back", "pillar_left_inner", "pillar_right_inner", "bar_height", "bar_top",
             "high_x", "high_y", "high_z", "low_x", "low_y", "low_z")


class Perceiver:
    """A calibrated rig (once) and the vision pipeline: a world's scene as tracking would estimate it."""

    def __init__(self, width: int = 640, height: int = 480):
        from services.vision.pipeline import palette_segmenter
        from services.vision.twin_calibration import calibrate_in
        from twin.cameras import StereoCameras, StereoRig
        from twin.scenario import default
        from twin.world import World

        self.twin_rig = StereoRig(width=width, height=height)
        world = World(default())
        self.report = calibrate_in(world.scene, StereoCameras(world.scene, self.twin_rig), self.twin_rig)
        self.rig = self.report.rig
        self.segmenter = palette_segmenter()

    def scene(self, scenario):
        """tracking's Scene message for the staged `scenario` (the object at rest, no demonstrator)."""
        from services.nodes.tracking import scene_message
        from services.vision.pipeline import scene_from_frame
        from services.vision.scene import Apparatus
        from twin.cameras import StereoCameras
        from twin.world import World

        world = World(scenario)
        images = StereoCameras(world.scene, self.twin_rig).capture()
        est = scene_from_frame(self.rig, self.segmenter, images["left"], images["right"], Apparatus())
        return scene_message(est, 0.0)

    def workspace(self, scenario):
        from services.nodes.planner import workspace_from_scene

        return workspace_from_scene(self.scene(scenario))


def errors(scene, scenario) -> dict[str, float]:
    """Signed errors (m) estimate - truth of every coordinate the planner uses; NaN where not seen."""
    from twin import layout

    truth = layout.workspace_of(scenario)
    b, e = truth.bridge, {}
    e["deck_front"] = scene.deck[0] - b.deck[0]
    e["deck_back"] = scene.deck[1] - b.deck[1]
    e["pillar_left_inner"] = scene.pillars["left"][1] - b.pillars["left"][1]
    e["pillar_right_inner"] = scene.pillars["right"][3] - b.pillars["right"][3]
    e["bar_height"] = scene.bar_height - b.bar_height
    e["bar_top"] = scene.bar_top - b.bar_top
    for g, t in truth.targets.items():
        seen = scene.targets.get(g)
        for i, axis in enumerate("xyz"):
            want = (*t.position, t.height)[i]
            e[f"{g}_{axis}"] = float("nan") if seen is None else seen[i] - want
    obj = scene.object_position
    for i, axis in enumerate("xy"):
        e[f"object_{axis}"] = float("nan") if obj is None else obj[i] - truth.object_position[i]
    size = scene.object_size
    for i, axis in enumerate("xyz"):
        e[f"object_size_{axis}"] = float("nan") if size is None else size[i] - truth.object_size[i]
    e["bar_wrong"] = float(bool(scene.bar) != bool(b.bar))  # 1 where the bar was seen wrongly (counted, not in mm)
    return e


def main(argv: list[str] | None = None) -> int:
    from services.bench.placing import perturbed
    from twin import scenario as scn

    ap = argparse.ArgumentParser(prog="python -m services.bench.scene_error", description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    perceiver = Perceiver()
    rows = []
    for w in range(args.worlds):
        s = perturbed(scn.default(), np.random.default_rng(args.seed * 1000 + w))
        try:
            row = errors(perceiver.scene(s), s)
        except Exception as exc:  # a world vision cannot estimate is a finding, not a crash
            row = {"failed": f"{type(exc).__name__}: {exc}"}
        rows.append(row)
        print(json.dumps({"world": w} | {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}),
              file=sys.stderr, flush=True)
    ok = [r for r in rows if "failed" not in r]
    keys = sorted({k for r in ok for k in r})
    summary = {}
    summary["bar_wrong"] = int(sum(r.get("bar_wrong", 0.0) for r in ok))
    for k in keys:
        if k == "bar_wrong":
            continue
        v = np.abs([r[k] for r in ok if np.isfinite(r[k])])
        if len(v):
            summary[k] = {"p95_mm": round(1e3 * float(np.percentile(v, 95)), 2), "max_mm": round(1e3 * float(v.max()), 2),
                          "seen": int(len(v))}
    furniture = np.abs([r[k] for r in ok for k in FURNITURE if np.isfinite(r.get(k, np.nan))])
    out = {"worlds": args.worlds, "estimated": len(ok), "calibration_rms_px": round(perceiver.report.rms_px, 3),
           "furniture_max_mm": round(1e3 * float(furniture.max()), 2) if len(furniture) else None,
           "furniture_p95_mm": round(1e3 * float(np.percentile(furniture, 95)), 2) if len(furniture) else None,
           "per_coordinate": summary}
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
