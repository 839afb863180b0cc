"""Seeded instances and fixed splits of the SAPIEN task families (no simulation)."""

import dataclasses

import numpy as np
import pytest

from sb3_gasil.envs.maniskill import MoveBucketEnv, OpenCabinetDoorEnv, OpenCabinetDrawerEnv, PushChairEnv
from sb3_gasil.envs.maniskill.instances import BucketInstance, CabinetInstance, ChairInstance, InstanceSplit

TASKS = [(OpenCabinetDrawerEnv, 42, 10), (OpenCabinetDoorEnv, 25, 10), (PushChairEnv, 26, 10), (MoveBucketEnv, 29, 10)]


def _geometry(inst) -> tuple:
    """Every field but the id: what makes two instances the same object."""
    return tuple(repr(v) for k, v in dataclasses.asdict(inst).items() if k != "instance_id")


@pytest.mark.parametrize("cls,n_train,n_heldout", TASKS)
def test_split_counts_follow_the_paper(cls, n_train, n_heldout):
    cat = cls.category_of(0)
    assert len(cat.ids("train")) == n_train and len(cat.ids("heldout")) == n_heldout
    assert set(cat.ids("train")).isdisjoint(cat.ids("heldout"))
    assert cat.ids("all") == cat.ids("train") + cat.ids("heldout")


@pytest.mark.parametrize("cls,n_train,n_heldout", TASKS)
def test_heldout_instances_differ_in_geometry_from_training_ones(cls, n_train, n_heldout):
    cat = cls.category_of(0)
    train = {_geometry(cat[i]) for i in cat.ids("train")}
    assert len(train) == n_train, "training instances are all distinct"
    for i in cat.ids("heldout"):
        assert _geometry(cat[i]) not in train


@pytest.mark.parametrize(
    "make", [lambda i, s: CabinetInstance.generate(i, s, "drawer"), lambda i, s: CabinetInstance.generate(i, s, "door"),
             ChairInstance.generate, BucketInstance.generate],
)
def test_same_seed_gives_the_same_instance(make):
    assert make(7, 3) == make(7, 3)
    assert _geometry(make(7, 3)) != _geometry(make(7, 4))
    assert _geometry(make(7, 3)) != _geometry(make(8, 3))


def test_cabinet_geometry_varies_as_the_category_says():
    drawers = [CabinetInstance.generate(i, 0, "drawer") for i in range(52)]
    doors = [CabinetInstance.generate(i, 0, "door") for i in range(35)]
    assert {d.n_parts for d in drawers} == {1, 2, 3}
    assert {d.handle.kind for d in drawers} == {"hbar", "vbar", "knob"}
    assert {d.n_parts for d in doors} == {1, 2}
    assert {d.hinge_sides[d.target] for d in doors} == {-1, 1}
    assert len({round(d.width, 4) for d in drawers}) == 52
    for d in doors:
        assert 1.1 <= d.travel <= 1.4 and all(s in (-1, 1) for s in d.hinge_sides)
        if d.n_parts == 2:
            assert d.hinge_sides == (-1, 1), "a pair of doors hinges on the outer edges"
    for d in drawers:
        assert 0.18 <= d.travel <= 0.3
        z = d.handle_centre()[2]
        assert 0.5 < z < 0.95, "handles sit where a floor-mounted Panda holds its hand level"


def test_chairs_and_buckets_vary():
    chairs = [ChairInstance.generate(i, 0) for i in range(36)]
    buckets = [BucketInstance.generate(i, 0) for i in range(39)]
    assert {c.n_legs for c in chairs} == {4, 5}
    assert np.ptp([c.back_h for c in chairs]) > 0.1 and np.ptp([c.wheel_r for c in chairs]) > 0.01
    assert np.ptp([b.radius for b in buckets]) > 0.03 and np.ptp([b.height for b in buckets]) > 0.05
    assert all(b.ball_r < b.radius for b in buckets)


def test_bad_ids_and_splits_are_refused():
    cat = OpenCabinetDrawerEnv.category_of(0)
    with pytest.raises(KeyError, match="instance_id 99"):
        cat[99]
    with pytest.raises(ValueError, match="split"):
        cat.ids("test")
    with pytest.raises(ValueError, match="expected 2 \\+ 1 instances"):
        InstanceSplit([1, 2], 2, 1)
    with pytest.raises(ValueError, match="kind"):
        CabinetInstance.generate(0, 0, "shelf")
