"""The posture network: sampling, determinism, the on-disk cache."""

import numpy as np
import pytest

from planner import network
from planner.collision import bodies, in_collision
from planner.errors import NetworkCacheError, PlannerInputError
from planner.kinematics import fk

SMALL = network.NetworkParams(nodes=300, k=8, seed=3)


def test_nodes_are_within_limits_clear_of_the_table_and_partly_in_the_work_volume(model):
    net = network.build(model, SMALL)
    assert net.size == 300
    assert np.all(net.nodes >= model.lower) and np.all(net.nodes <= model.upper)
    frames = fk(model, net.nodes)
    assert not in_collision(network._table_scene(), bodies(model, frames, "open", None)).any()
    p = frames[:, -1, :3, 3]
    inside = np.all((p >= network.WORK_BOX[:, 0]) & (p <= network.WORK_BOX[:, 1]), axis=1)
    assert inside.sum() >= 150


def test_same_seed_same_network_other_seed_other_network(model):
    a, b = network.build(model, SMALL), network.build(model, SMALL)
    c = network.build(model, network.NetworkParams(nodes=300, k=8, seed=4))
    assert np.array_equal(a.nodes, b.nodes) and not np.array_equal(a.nodes, c.nodes)


def test_cache_round_trip_and_mismatch(model, tmp_path):
    built = network.load_or_build(model, SMALL, tmp_path)
    path = tmp_path / network.cache_name(model, SMALL)
    assert path.exists()
    again = network.load_or_build(model, SMALL, tmp_path)
    assert np.array_equal(built.nodes, again.nodes)
    with pytest.raises(NetworkCacheError, match="other parameters"):
        network.load(path, model, network.NetworkParams(nodes=301, k=8, seed=3))
    path.write_bytes(b"not a network")
    with pytest.raises(NetworkCacheError, match="cannot read"):
        network.load(path, model, SMALL)
    assert np.array_equal(network.load_or_build(model, SMALL, tmp_path).nodes, built.nodes)  # rebuilt


def test_bad_parameters_are_named():
    with pytest.raises(PlannerInputError, match="nodes"):
        network.NetworkParams(nodes=3)


@pytest.mark.parametrize("how", ["empty", "truncated"])
def test_an_empty_or_truncated_cache_is_reported_with_its_path_and_rebuilt(model, tmp_path, how, caplog):
    built = network.load_or_build(model, SMALL, tmp_path)
    path = tmp_path / network.cache_name(model, SMALL)
    data = path.read_bytes()
    path.write_bytes(b"" if how == "empty" else data[: len(data) // 2])
    with pytest.raises(NetworkCacheError, match="cannot read"):
        network.load(path, model, SMALL)
    rebuilt = network.load_or_build(model, SMALL, tmp_path)  # no crash (and no crash loop at start)
    assert np.array_equal(rebuilt.nodes, built.nodes)
    assert [r for r in caplog.records if str(path) in r.getMessage() and "rebuilding" in r.getMessage()]
    assert np.array_equal(network.load(path, model, SMALL).nodes, built.nodes)  # the cache is whole again
