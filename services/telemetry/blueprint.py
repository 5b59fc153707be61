"""The Rerun layout of a mirrorfield recording (entity paths: services/telemetry/recording.py).

Left: the robot, the workspace and what the robot does in 3-D (URDF with live joint transforms, the table,
bridge, targets, object, vision's hand and object, the planner's posture network, wavefront and chosen
path), drawn in the world frame (tf#/world, where the URDF's base_link is placed), over three text logs:
the protocol's events, the planner's verdicts (e.g. "wrist hits bar") and tracking's verdicts. Right: both
cameras with vision's blobs and tracks, then a bar chart of every field's activation (STS, PF, F5, PFC,
CUE) scrubbable in sim time, then the field peaks, R(t) alone on its 0-1 axis, the wavefront's reach (in
nodes, thousands), vision's confidences and cognition's decisions.

Every process that opens the recording sends this layout (services/telemetry/sink.py), and `mirrorfield
viewer` hands it to the viewer as a .rbl file (`save`), so a saved .rrd opens with it too.
"""

from __future__ import annotations

from pathlib import Path

from cognition.layout import FIELDS
from services.telemetry.recording import WORLD_FRAME  # the 3-D view's target frame (the URDF is joined to it)


def build():
    """The blueprint (rerun.blueprint.Blueprint)."""
    import rerun.blueprint as rrb

    cameras = rrb.Horizontal(*(rrb.Spatial2DView(origin=f"camera/{c}", name=f"{c} camera") for c in ("left", "right")))
    fields = rrb.Grid(*(rrb.BarChartView(origin=f"cognition/fields/{f}", name=f) for f in FIELDS), grid_columns=4)
    series = rrb.Horizontal(
        rrb.TimeSeriesView(origin="cognition/peak", name="field peaks (max u)"),
        rrb.TimeSeriesView(origin="planner/R", name="R(t)", axis_y=rrb.ScalarAxis(range=(-0.05, 1.05))),
        rrb.TimeSeriesView(origin="planner/wavefront_reach", name="wavefront reach (nodes)"),
        rrb.TimeSeriesView(origin="tracking/confidence", name="vision confidence"),
        rrb.TextLogView(origin="cognition", name="decisions"))
    world = rrb.Spatial3DView(origin="world", name="robot and workspace",
                              spatial_information=rrb.SpatialInformation(target_frame=WORLD_FRAME))
    texts = rrb.Horizontal(rrb.TextLogView(origin="trial", name="protocol"),
                           rrb.TextLogView(origin="planner", name="planner"),
                           rrb.TextLogView(origin="tracking", name="tracking"))
    left = rrb.Vertical(world, texts, row_shares=[3, 1])
    right = rrb.Vertical(cameras, fields, series, row_shares=[2, 2, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]), rrb.TimePanel(state="expanded"),
                         collapse_panels=False)


def save(path: Path, application_id: str | None = None) -> Path:
    """Write the layout as a blueprint file (.rbl) that `rerun FILE.rrd FILE.rbl` opens beside a recording."""
    from services.telemetry.sink import APP_ID

    build().save(application_id or APP_ID, str(path))
    return Path(path)


def send(telemetry) -> None:
    """Send the layout into `telemetry`'s recording (a no-op when telemetry is off)."""
    if telemetry.enabled:
        telemetry.send_blueprint(build())
