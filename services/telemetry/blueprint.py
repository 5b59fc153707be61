"""The Rerun layout of a mirrorfield recording (entity paths: services/telemetry/recording.py).

Left: the robot, the workspace and what the robot does in 3-D (URDF with live joint transforms, the object,
vision's hand and object, the planner's wavefront and chosen path) over the protocol's event log. Right:
both cameras with vision's blobs and tracks, then a bar chart of every field's activation (STS, PF, F5,
PFC, CUE) scrubbable in sim time, then the field peaks, R(t) and the decisions over time.
"""

from __future__ import annotations

from cognition.layout import FIELDS


def build():
    """The blueprint (rerun.blueprint.Blueprint)."""
    import rerun.blueprint as rrb

    cameras = rrb.Horizontal(*(rrb.Spatial2DView(origin=f"camera/{c}", name=f"{c} camera") for c in ("left", "right")))
    fields = rrb.Grid(*(rrb.BarChartView(origin=f"cognition/fields/{f}", name=f) for f in FIELDS), grid_columns=4)
    series = rrb.Horizontal(
        rrb.TimeSeriesView(origin="cognition/peak", name="field peaks (max u)"),
        rrb.TimeSeriesView(origin="planner", name="R(t)"),
        rrb.TextLogView(origin="cognition", name="decisions"))
    left = rrb.Vertical(rrb.Spatial3DView(origin="world", name="robot and workspace"),
                        rrb.TextLogView(origin="trial", name="protocol"), row_shares=[3, 1])
    right = rrb.Vertical(cameras, fields, series, row_shares=[2, 2, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]), rrb.TimePanel(state="expanded"),
                         collapse_panels=False)


def send(telemetry) -> None:
    """Send the layout into `telemetry`'s recording (a no-op when telemetry is off)."""
    if telemetry.enabled:
        telemetry.send_blueprint(build())
