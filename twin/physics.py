"""Physics configuration of the twin: time step, solver iterations, contact offsets and friction materials.

PhysX reads its scene, body and shape configs when a scene or body is *created*, so `configure` must run
before `sapien.Scene()`; `create_scene` does both and is how twin/world.py and the tests make a scene.

Why these numbers (PLATFORM.md, grasp stability; measured with tests/twin/test_execution.py and
twin/physics_bench.py on the default 0.14 kg box): dt = 1/250 s with 12 position iterations holds both
grips through a transport as well as PLATFORM.md's 1/500 s with 20 iterations does (the object within
6 mm of grasp_pg and 7 mm of grasp_fg, tilted under 1 deg, against 10 and 9 mm at 1/500 s) and runs
about 2.5 to 4 times faster, which is what the >= 10 real-time target needs. Margins at these settings:
PG holds up to 0.3 kg and drops 0.6 kg; FG holds 1 kg; 0.04 to 0.06 m wide boxes are held.
Restitution 0 so a closing finger does not knock the object
away; a 2 mm contact offset (PhysX's default 1 cm makes every nearby finger a speculative contact for
the solver; 2 mm is what a fingertip moving at 0.5 m/s covers in one step); friction 1.0 on the
hand, 0.8 on the object, 0.6 on the furniture (PhysX averages the two materials of a contact); a
torsional patch on the fingertips so a two-point pinch resists spinning. Enhanced determinism is on, so
the same inputs give the same trajectory bit for bit (ARCHITECTURE.md section 4).

Errors: `PhysicsError` (a ValueError) for a configuration that cannot work.
"""

from __future__ import annotations

from dataclasses import dataclass

import sapien


class PhysicsError(ValueError):
    """A physics configuration that cannot be used; the message names the field."""


@dataclass(frozen=True)
class Friction:
    static: float
    dynamic: float
    restitution: float = 0.0


@dataclass(frozen=True)
class PhysicsConfig:
    dt: float = 1.0 / 250.0  # s
    solver_position_iterations: int = 12
    solver_velocity_iterations: int = 1
    contact_offset: float = 0.002  # m
    rest_offset: float = 0.0  # m
    sleep_threshold: float = 0.0  # never put a held object to sleep
    enhanced_determinism: bool = True
    friction_every_iteration: bool = True
    pcm: bool = True
    finger: Friction = Friction(1.0, 1.0)
    object: Friction = Friction(0.8, 0.8)
    furniture: Friction = Friction(0.6, 0.6)
    fingertip_patch_radius: float = 0.008  # m: torsional friction patch on the fingertip spheres


def validate(cfg: PhysicsConfig) -> PhysicsConfig:
    if not 1e-4 <= cfg.dt <= 0.02:
        raise PhysicsError(f"dt: {cfg.dt} s is outside [1e-4, 0.02] s")
    if not 1 <= cfg.solver_position_iterations <= 255:
        raise PhysicsError(f"solver_position_iterations: {cfg.solver_position_iterations} not in [1, 255]")
    if not 0 <= cfg.solver_velocity_iterations <= 255:
        raise PhysicsError(f"solver_velocity_iterations: {cfg.solver_velocity_iterations} not in [0, 255]")
    if not 0 <= cfg.rest_offset < cfg.contact_offset:
        raise PhysicsError("contact_offset: must exceed rest_offset, both >= 0")
    for name in ("finger", "object", "furniture"):
        f = getattr(cfg, name)
        if f.static < 0 or f.dynamic < 0 or not 0 <= f.restitution <= 1:
            raise PhysicsError(f"{name}: friction must be >= 0 and restitution in [0, 1], got {f}")
    return cfg


def configure(cfg: PhysicsConfig = PhysicsConfig()) -> None:
    """Set PhysX's global scene/body/shape configs and default material (before creating a scene)."""
    validate(cfg)
    sapien.physx.set_scene_config(
        bounce_threshold=2.0,
        enable_pcm=cfg.pcm,
        enable_tgs=True,
        enable_ccd=False,
        enable_enhanced_determinism=cfg.enhanced_determinism,
        enable_friction_every_iteration=cfg.friction_every_iteration,
        cpu_workers=0,
    )
    sapien.physx.set_body_config(
        solver_position_iterations=cfg.solver_position_iterations,
        solver_velocity_iterations=cfg.solver_velocity_iterations,
        sleep_threshold=cfg.sleep_threshold,
    )
    sapien.physx.set_shape_config(contact_offset=cfg.contact_offset, rest_offset=cfg.rest_offset)
    sapien.physx.set_default_material(cfg.furniture.static, cfg.furniture.dynamic, cfg.furniture.restitution)


def create_scene(cfg: PhysicsConfig = PhysicsConfig()) -> sapien.Scene:
    """A SAPIEN scene (physics + render system) configured for grasping, with its time step set."""
    configure(cfg)
    scene = sapien.Scene()
    scene.set_timestep(cfg.dt)
    return scene


def material(friction: Friction) -> sapien.physx.PhysxMaterial:
    return sapien.physx.PhysxMaterial(friction.static, friction.dynamic, friction.restitution)
