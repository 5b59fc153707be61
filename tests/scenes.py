"""Test helper: a Scene message (what tracking publishes) holding a scenario's true geometry.

Stand-ins for tracking use it; the real tracking estimates the same fields from the cameras
(services/vision/scene.py). The planner turns it into its Workspace (services/nodes/planner.py).
"""

from bus.messages import Scene
from twin import layout


def scene_message_of(scenario, t: float = 0.0, **changes) -> Scene:
    """The Scene a perfect tracker would publish for `scenario`; `changes` override message fields."""
    ws = layout.workspace_of(scenario)
    b = ws.bridge
    fields = dict(
        t=t, bridge_position=list(scenario.bridge.position), bar_height=b.bar_height, bar_top=b.bar_top,
        targets={g: [*tg.position, tg.height] for g, tg in ws.targets.items()},
        object_position=[float(v) for v in ws.object_start()], object_color=scenario.object.color,
        markers_seen=4, deck=list(b.deck), pillars={s: list(p) for s, p in b.pillars.items()},
        target_sizes={g: list(tg.size) for g, tg in ws.targets.items()}, object_size=list(ws.object_size),
        bar=b.bar,
        objects={o.color: [o.position[0], o.position[1], o.size[2] / 2] for o in scenario.objects},
        object_sizes={o.color: list(o.size) for o in scenario.objects})
    return Scene(**(fields | changes))
