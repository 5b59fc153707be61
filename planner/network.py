"""The posture network (MODEL.md section 5): N stored postures over the joint space, cached on disk.

Sampling (why): uniform joint samples mostly hold the hand in the air behind or above the robot, so
half of the nodes are drawn uniformly in SAMPLE_BOX and half are kept only when the flange lies in the
work volume over the table in front of the robot (WORK_BOX), where all acts happen; nodes whose arm or
open hand cut the table are dropped (the cell's table is the same in every scene, planner/workspace.py). The
graph itself (k nearest neighbours among the nodes valid for one query, w = exp(-d), d the Euclidean
joint distance) is built per query by planner/search.py, because P_O and P_F5 differ per phase.

Cache: `load_or_build(model, params, cache_dir)` keeps an .npz named by a hash of the robot model and
the parameters; a file that does not match raises NetworkCacheError and is rebuilt.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from bus.files import save_npz
from planner.collision import NodeMasks, Scene, bodies, in_collision
from planner.errors import NetworkCacheError, PlannerInputError
from planner.kinematics import fk
from planner.robot import RobotModel
from planner.workspace import table_box

log = logging.getLogger(__name__)

DEG = math.pi / 180.0
SAMPLE_BOX = np.array([[-120, 120], [-170, 30], [-60, 156], [-185, 185], [-120, 120], [-180, 180]]) * DEG
WORK_BOX = np.array([[0.15, 0.95], [-0.50, 0.50], [0.0, 0.45]])  # flange x, y, z (m)
FORMAT = 2  # 2: nodes whose open hand meets the base or the upper arm are dropped too
NEAR = 24  # neighbours kept per node for the queries' kNN graphs (3 k: a query keeps 77-90 % of the nodes)


@dataclass(frozen=True)
class NetworkParams:
    nodes: int = 3000
    k: int = 8  # neighbours per node: fewer, shorter edges fail the lazy check less (bench: k 8 beat 10, 12)
    seed: int = 0
    work_share: float = 0.5  # part of the nodes with the flange in WORK_BOX

    def __post_init__(self) -> None:
        if self.nodes < 10 or self.k < 2 or not 0.0 <= self.work_share <= 1.0:
            raise PlannerInputError(f"network params: need nodes >= 10, k >= 2, work_share in [0, 1], got {self}")


@dataclass
class PostureNetwork:
    """Nodes (N, 6) in rad and what they were built for; grows by refinement."""

    nodes: np.ndarray
    params: NetworkParams
    model_key: str
    build_s: float = 0.0
    _frames: tuple | None = field(default=None, repr=False, compare=False)  # (model, fk of the nodes)
    _near: tuple | None = field(default=None, repr=False, compare=False)  # (dist, idx) of `neighbours`
    _masks: NodeMasks | None = field(default=None, repr=False, compare=False)  # of `masks`

    @property
    def size(self) -> int:
        return len(self.nodes)

    def frames(self, model: RobotModel) -> np.ndarray:
        """Forward kinematics of every node (N, 7, 4, 4), computed once per network and model: P_O and
        P_F5 differ per query, the nodes' link frames do not (planner/search.py tests them all per query)."""
        if self._frames is None or self._frames[0] is not model or len(self._frames[1]) != len(self.nodes):
            self._frames = (model, fk(model, self.nodes))
        return self._frames[1]

    def neighbours(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The NEAR nearest other nodes of each of the network's first nodes, (dist, idx) (N0, NEAR)
        by distance (scipy cKDTree), computed once per network: planner/search.py takes a query's k
        nearest valid neighbours from them (N0 = the size when first asked; nodes added later by
        refinement are not in them). None when two nodes coincide (a node would not be its own
        nearest: search.py then queries every row itself)."""
        if self._near is None:
            n = min(NEAR + 1, len(self.nodes))
            dist, idx = cKDTree(self.nodes).query(self.nodes, k=n)
            own = np.array_equal(idx[:, 0], np.arange(len(self.nodes))) and bool((dist[:, 1:2] > 0).all())
            self._near = (dist[:, 1:], idx[:, 1:]) if own else ()
        return self._near or None

    def masks(self, model: RobotModel) -> NodeMasks:
        """The memo of what the nodes' shapes hit (planner.collision.NodeMasks), kept for the nodes'
        current frames: the queries of one scene, and every query's table, test the same shapes."""
        frames = self.frames(model)
        if self._masks is None or self._masks.frames is not frames:
            self._masks = NodeMasks(model, frames)
        return self._masks

    def copy(self) -> "PostureNetwork":
        return PostureNetwork(self.nodes.copy(), self.params, self.model_key, self.build_s, self._frames, self._near,
                              self._masks)

    def add(self, q: np.ndarray) -> None:
        q = np.atleast_2d(q)
        if self._frames is not None and len(q):
            model, frames = self._frames
            self._frames = (model, np.concatenate([frames, fk(model, q)]))
        self.nodes = np.concatenate([self.nodes, q], axis=0)


def _table_scene() -> Scene:
    t = table_box()
    return Scene(("table",), ("table",), np.array([t.lower]), np.array([t.upper]), False, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0))


def build(model: RobotModel, params: NetworkParams = NetworkParams()) -> PostureNetwork:
    t0 = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    lo = np.maximum(SAMPLE_BOX[:, 0], model.lower)
    hi = np.minimum(SAMPLE_BOX[:, 1], model.upper)
    table = _table_scene()
    want_work = int(round(params.nodes * params.work_share))
    work, free = [], []
    n_work = n_free = 0
    while n_work < want_work or n_free < params.nodes - want_work:
        q = rng.uniform(lo, hi, size=(4096, model.dof))
        frames = fk(model, q)
        ok = ~in_collision(table, bodies(model, frames, "open", None))
        p = frames[:, -1, :3, 3]
        inside = np.all((p >= WORK_BOX[:, 0]) & (p <= WORK_BOX[:, 1]), axis=1)
        work.append(q[ok & inside])
        free.append(q[ok & ~inside])
        n_work += int((ok & inside).sum())
        n_free += int((ok & ~inside).sum())
    nodes = np.concatenate([np.concatenate(work)[:want_work], np.concatenate(free)[:params.nodes - want_work]])
    return PostureNetwork(nodes, params, model.key(), time.perf_counter() - t0)


def cache_name(model: RobotModel, params: NetworkParams) -> str:
    digest = hashlib.sha256(repr((FORMAT, model.key(), sorted(asdict(params).items()))).encode()).hexdigest()
    return f"network-{digest[:16]}.npz"


def save(net: PostureNetwork, path: Path) -> None:
    """Cache `net` at `path` all or nothing (bus.files: temporary file, fsync, rename); OSError on failure."""
    save_npz(path, nodes=net.nodes, model_key=net.model_key, params=repr(sorted(asdict(net.params).items())),
             build_s=net.build_s)


def load(path: Path, model: RobotModel, params: NetworkParams) -> PostureNetwork:
    try:
        with np.load(path, allow_pickle=False) as data:
            nodes, key, prm, build_s = data["nodes"], str(data["model_key"]), str(data["params"]), float(data["build_s"])
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:  # EOFError: an empty file
        raise NetworkCacheError(f"cannot read the cached network {path}: {exc}") from exc
    if key != model.key() or prm != repr(sorted(asdict(params).items())):
        raise NetworkCacheError(f"{path} was built for another robot model or other parameters")
    if nodes.ndim != 2 or nodes.shape[1] != model.dof:
        raise NetworkCacheError(f"{path}: nodes have shape {nodes.shape}")
    return PostureNetwork(nodes, params, key, build_s)


def load_or_build(model: RobotModel, params: NetworkParams = NetworkParams(),
                  cache_dir: str | Path | None = None) -> PostureNetwork:
    """The network from the cache when there is a matching file, else built (and cached)."""
    if cache_dir is None:
        return build(model, params)
    path = Path(cache_dir) / cache_name(model, params)
    if path.exists():
        try:
            return load(path, model, params)
        except NetworkCacheError as exc:  # stale or broken (truncated, empty): said once, rebuilt below
            log.warning("%s; rebuilding the posture network", exc)
    net = build(model, params)
    try:
        save(net, path)
    except OSError as exc:  # a cache: the network in memory serves all the same
        log.warning("cannot cache the posture network at %s: %s", path, exc)
    return net
