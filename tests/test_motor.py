"""The human motor model (csa_cli.core.motor), the baseline experts' times from it, and
the operators' perception noise (csa_cli.core.variability.perceived)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import ROOT

from csa_cli.core.motor import (
    HAND,
    TELEOPERATION,
    MotorModel,
    move_time,
    path_length,
    peak_speed,
)
from csa_cli.core.reference import nominal_reference
from csa_cli.core.variability import (
    PartPose,
    PathOffset,
    Region,
    Target,
    World,
    perceived,
    world_of,
)
from csa_cli.files.model_file import load_model
from csa_cli.learn import learn_task, model_surface
from csa_cli.operators.baseline import (
    BaselineExpertConfig,
    ManualExpert,
    declared_widths,
    intended_path,
)
from csa_cli.operators.expert import ExpertConfig, ExpertOperator, Observation, perception_rng

M = MotorModel(fitts_a=0.2, fitts_b=0.1, steer_a=0.05, steer_b=0.04, max_speed=1.0, width=0.01)


# -- the laws ------------------------------------------------------------------------------


def test_fitts_law_values_at_known_points():
    assert M.fitts_time(0.0, 0.01) == pytest.approx(0.2)  # log2(1) = 0
    assert M.fitts_time(0.01, 0.01) == pytest.approx(0.3)  # D = W: one bit
    assert M.fitts_time(0.07, 0.01) == pytest.approx(0.5)  # log2(8) = 3 bits
    assert M.fitts_time(0.07) == M.fitts_time(0.07, 0.01)  # the model's own width


def test_steering_law_values_at_known_points():
    assert M.steering_time(0.0, 0.01) == pytest.approx(0.05)
    assert M.steering_time(0.3, 0.01) == pytest.approx(0.05 + 0.04 * 30)
    assert M.steering_time(0.3) == M.steering_time(0.3, 0.01)


def test_laws_grow_with_distance_and_tightness_and_are_scale_free():
    ids = np.linspace(0.0, 200.0, 50)
    t_f = [M.fitts_time(r * 0.01, 0.01) for r in ids]
    t_s = [M.steering_time(r * 0.01, 0.01) for r in ids]
    assert np.all(np.diff(t_f) > 0) and np.all(np.diff(t_s) > 0)
    widths = [0.02, 0.01, 0.005, 0.001]  # tighter and tighter
    assert np.all(np.diff([M.fitts_time(0.2, w) for w in widths]) > 0)
    assert np.all(np.diff([M.steering_time(0.2, w) for w in widths]) > 0)
    for k in (0.25, 4.0):  # (D, W) and (L, W) in another frame: the same index
        assert M.fitts_time(0.2 * k, 0.004 * k) == pytest.approx(M.fitts_time(0.2, 0.004))
        assert M.steering_time(0.2 * k, 0.004 * k) == pytest.approx(M.steering_time(0.2, 0.004))


def test_a_negative_intercept_never_gives_a_negative_time():
    m = dataclasses.replace(M, fitts_a=-0.5, steer_a=-0.5)
    assert m.fitts_time(0.0) == 0.0 and m.steering_time(0.0) == 0.0


@pytest.mark.parametrize("field", ["fitts_b", "steer_b", "max_speed", "width"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_motor_model_refuses_non_positive_slopes_speeds_widths(field, bad):
    with pytest.raises(ValueError, match=field):
        MotorModel(**{field: bad})


def _line(length: float, duration: float, dt: float = 0.01) -> np.ndarray:
    """A straight path of ``length`` m run at constant speed over ``duration`` s."""
    s = np.linspace(0.0, length, int(round(duration / dt)) + 1)
    return np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)


def test_move_time_is_the_law_unless_the_speed_cap_binds():
    p = _line(0.2, 1.0)
    assert path_length(p) == pytest.approx(0.2)
    assert peak_speed(p, 0.01) == pytest.approx(0.2)
    assert move_time(M, p, 0.01) == pytest.approx(M.fitts_time(0.2))
    assert move_time(M, p, 0.01, 0.002, steer=True) == pytest.approx(M.steering_time(0.2, 0.002))
    slow = dataclasses.replace(M, max_speed=0.05)  # 0.2 m at <= 0.05 m/s: >= 4 s
    assert move_time(slow, p, 0.01) == pytest.approx(4.0)
    assert move_time(slow, p, 0.01, steer=True) == pytest.approx(4.0)
    # the cap reads the peak, not the mean: a path that stops half way
    q = np.concatenate([_line(0.1, 0.5), np.tile([[0.1, 0.0, 0.0]], (50, 1))])
    assert move_time(slow, q, 0.01) == pytest.approx(len(q[1:]) * 0.01 * 0.2 / 0.05)


def test_teleoperation_is_slower_than_the_hand():
    for d, w in ((0.3, 0.01), (0.08, 0.002), (0.01, 0.01)):
        assert TELEOPERATION.fitts_time(d, w) > HAND.fitts_time(d, w)
        assert TELEOPERATION.steering_time(d, w) > HAND.steering_time(d, w)
    assert TELEOPERATION.max_speed < HAND.max_speed


# -- the manual expert's time emerges from the path -------------------------------------------


@pytest.fixture(scope="module")
def rivets(tmp_path_factory):
    path = tmp_path_factory.mktemp("motor") / "rivets.model"
    learn_task(ROOT / "tasks" / "rivets.yaml", path)
    model = load_model(path)
    surf = model_surface(model)
    return model.task, surf, nominal_reference(model, surf)


def _hand_time(task, surf, ref, world=None, config=None, expert=None) -> float:
    """s until the manual expert's script ends (no simulation needed: no robot)."""
    ex = ManualExpert(task, surf, ref, expert or ExpertConfig(noise=0.0),
                      config or BaselineExpertConfig(), 1e-3, world)  # fmt: skip
    k = 0
    while ex.active(k * 1e-3):
        ex.read(k * 1e-3)
        k += 1
    return k * 1e-3


def test_declared_tolerances_become_widths(rivets):
    task, _, _ = rivets
    ends, tubes = declared_widths(task)
    assert ends == {f"insert_{k}": pytest.approx(0.002) for k in (1, 2, 3)}  # 2 x 1 mm
    assert tubes == {}


def test_the_manual_time_is_faster_than_nominal_and_the_divisible_model_slower(rivets):
    task, surf, ref = rivets
    t_hand = _hand_time(task, surf, ref)
    assert t_hand < ref.duration
    slow = BaselineExpertConfig(manual_motor=TELEOPERATION)
    assert _hand_time(task, surf, ref, config=slow) > t_hand


def test_a_tighter_tolerance_takes_the_hand_longer(rivets):
    """The declared insert tolerance sets the Fitts width of the inserts: tighter is
    slower (no table of times: the task's own data)."""
    task, surf, ref = rivets
    base = _hand_time(task, surf, ref)

    def with_tolerance(tol):
        q = [dataclasses.replace(m, fields={**m.fields, "tolerance": tol}) for m in task.quality]
        return dataclasses.replace(task, quality=tuple(q))

    tight = _hand_time(with_tolerance(0.0002), surf, ref)
    loose = _hand_time(with_tolerance(0.005), surf, ref)
    assert loose < base < tight
    # three inserts, each log2(D/W + 1) longer by the bits the tighter width adds
    d = 0.082
    bits = math.log2(d / 0.0004 + 1) - math.log2(d / 0.002 + 1)
    assert tight - base == pytest.approx(3 * HAND.fitts_b * bits, abs=0.01)


def test_a_longer_path_takes_the_hand_longer(rivets):
    """A hole further from the holder (the drawn world): a longer transfer, a longer time."""
    task, surf, ref = rivets
    w = world_of(task.variability)
    base = _hand_time(task, surf, ref, w)
    far = dict(w.targets)
    t = far["hole_1"]
    far["hole_1"] = Target(t.nominal, t.true + np.array([0.0, 0.06, 0.0]), t.segments)
    longer = _hand_time(task, surf, ref, dataclasses.replace(w, targets=far))
    assert longer > base + 0.01


# -- perception noise ------------------------------------------------------------------------


def test_perception_noise_zero_is_the_world_itself(rivets):
    task, surf, _ = rivets
    w = world_of(task.variability)
    assert perceived(w, 0.0, perception_rng(0), surf) is w


def test_perception_noise_zero_leaves_the_operators_as_they_were(rivets):
    """sigma 0: the baseline's intended path is the one of the true world, bit for bit,
    and the corrective operator's input noise stream is untouched."""
    task, surf, ref = rivets
    w = world_of(task.variability)
    ex = ManualExpert(task, surf, ref, ExpertConfig(), BaselineExpertConfig(), 1e-3, w)
    cfg = ExpertConfig()
    want = intended_path(ref, task, surf, w, cfg.gain, cfg.notice_radius, cfg.anticipation,
                         cfg.footprint)  # fmt: skip
    assert np.array_equal(ex.intended.position, want.position)
    a = ExpertOperator(task, surf, ExpertConfig(seed=3), 1e-3, w)
    b = ExpertOperator(task, surf, ExpertConfig(seed=3, perception_noise=0.002), 1e-3, w)
    assert a.world is w and b.world is not w
    assert np.array_equal(a.rng.standard_normal(8), b.rng.standard_normal(8))  # own streams


def _expert_inputs(task, surf, world, cfg, n=6000):
    ex = ExpertOperator(task, surf, cfg, 1e-3, world)
    out = []
    for k in range(n):  # through the first transfer and insert (the mis-registered hole)
        seg = task.segments[min(int(k * 1e-3 / 2.0) + 3, 4)].name
        ex.observe(Observation(k * 1e-3, seg, "free", np.array([0.5, -0.09, 0.3]), 0.0))
        out.append(ex.read(k * 1e-3).axes)
    return np.array(out)


def test_perception_noise_changes_the_operators_deterministically_per_seed(rivets):
    task, surf, ref = rivets
    w = world_of(task.variability)

    def intended(seed, sigma):
        cfg = ExpertConfig(seed=seed, perception_noise=sigma)
        return ManualExpert(task, surf, ref, cfg, BaselineExpertConfig(), 1e-3, w).intended.position

    p0 = intended(1, 0.0)
    p1, p1b, p2 = intended(1, 0.002), intended(1, 0.002), intended(2, 0.002)
    assert np.array_equal(p1, p1b)  # the same seed: the same perception
    assert not np.array_equal(p1, p0) and not np.array_equal(p1, p2)
    dev = np.abs(p1 - p0).max()
    assert 1e-5 < dev < 0.02  # a few sigma at most
    # the corrective operator: the same targets seen off by the same errors
    c1 = _expert_inputs(task, surf, w, ExpertConfig(seed=1, noise=0.0, perception_noise=0.002))
    c1b = _expert_inputs(task, surf, w, ExpertConfig(seed=1, noise=0.0, perception_noise=0.002))
    c0 = _expert_inputs(task, surf, w, ExpertConfig(seed=1, noise=0.0))
    assert np.array_equal(c1, c1b) and not np.array_equal(c1, c0)
    seen = ExpertOperator(task, surf, ExpertConfig(seed=1, perception_noise=0.002), 1e-3, w).world
    for name, t in w.targets.items():
        assert np.array_equal(seen.targets[name].nominal, t.nominal)
        assert 0.0 < np.abs(seen.targets[name].true - t.true).max() < 0.01
    assert seen.drawn == w.drawn  # the run records the true draw


def test_perceived_moves_each_declared_deviation_and_keeps_the_rest():
    ro = np.zeros(3)
    w = World(
        targets={"t": Target(np.zeros(3), np.array([0.1, 0.0, 0.0]), ("s",))},
        regions={"r": Region(np.array([0.5, 0.5]), 0.1, 12.0)},
        path_offsets={"p": PathOffset(("s",), None, np.array([0.0, 0.01, 0.0]))},
        part_pose=PartPose(np.array([0.005, 0.0, 0.0]), np.array([0.0, 0.0, 0.1])),
        drawn={"t": {"offset": [0.1, 0.0, 0.0]}},
    )
    a = perceived(w, 0.001, np.random.default_rng(7))
    b = perceived(w, 0.001, np.random.default_rng(7))
    for x, y in ((a.targets["t"].true, w.targets["t"].true),
                 (a.path_offsets["p"].offset, w.path_offsets["p"].offset),
                 (a.part_pose.translation, w.part_pose.translation)):  # fmt: skip
        assert 0.0 < np.abs(x - y).max() < 0.006
    assert np.array_equal(a.targets["t"].true, b.targets["t"].true)
    assert np.array_equal(a.part_pose.rotation, w.part_pose.rotation)
    assert np.array_equal(a.targets["t"].nominal, ro)
    # no surface: the (u, v) centre is kept; the force and radius always
    assert np.array_equal(a.regions["r"].center_uv, w.regions["r"].center_uv)
    assert a.regions["r"].force == 12.0 and a.regions["r"].radius_uv == 0.1
    assert a.drawn == w.drawn
    with pytest.raises(ValueError, match="perception noise"):
        perceived(w, -0.001, np.random.default_rng(0))


def test_perceived_region_centre_moves_in_surface_units(rivets):
    _, surf, _ = rivets
    w = World(regions={"r": Region(np.array([0.5, 0.5]), 0.1, 12.0)})
    a = perceived(w, 0.002, np.random.default_rng(1), surf)
    from csa_cli.core.surface import point_at

    moved = np.asarray(point_at(surf, *a.regions["r"].center_uv)) - point_at(surf, 0.5, 0.5)
    assert 1e-5 < np.linalg.norm(moved) < 0.012  # metres on the part: a few sigma


def test_every_operator_parameter_is_in_the_operators_manual():
    doc = (ROOT / "docs" / "operators.md").read_text()
    for cls in (ExpertConfig, BaselineExpertConfig, MotorModel):
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}` |" in doc, f"{cls.__name__}.{f.name}"
    hand, tele = (dataclasses.asdict(m) for m in (HAND, TELEOPERATION))
    for name in hand:  # the manual's table gives both defaults
        assert f"| `{name}` | {hand[name]:g} | {tele[name]:g} |" in doc, name
