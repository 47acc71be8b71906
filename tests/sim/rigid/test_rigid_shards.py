"""The rigid world's shards: several MuJoCo models stepped in parallel threads, results independent of the threads."""

from __future__ import annotations

import numpy as np
import pytest

from skydock.config import SkydockConfig, with_overrides
from skydock.controllers import TeacherController
from skydock.sim.outcomes import Outcome
from skydock.sim.rigid.world import RigidRecoveryWorld


def _cfg(shard_pairs: int, threads: int = 1, **extra: object) -> SkydockConfig:
    return with_overrides(
        SkydockConfig(), {"rigid_world.shard_pairs": shard_pairs, "rigid_world.threads": threads, **extra}
    )


def test_layout_follows_shard_pairs_and_threads_are_capped() -> None:
    w = RigidRecoveryWorld(10, _cfg(4, threads=8), seed=0)
    assert [(sh.rows.start, sh.rows.stop) for sh in w.shards] == [(0, 4), (4, 8), (8, 10)]
    assert w.threads == 3  # capped at the number of shards
    w.threads = 1
    assert w.threads == 1
    w.threads = 0  # os.cpu_count()
    assert 1 <= w.threads <= 3
    np.testing.assert_array_equal(w.shard_of, [0, 0, 0, 0, 1, 1, 1, 1, 2, 2])
    # each pair sits at its grid cell in its shard's model, as in one model
    for sh in w.shards:
        np.testing.assert_array_equal(sh.qpos[:, 0, :3], w.origin[sh.rows])
    with pytest.raises(AttributeError, match="3 MuJoCo shards"):
        _ = w.data
    w.close()
    assert RigidRecoveryWorld(4, _cfg(4), seed=0).data.qpos.shape == (4 * 14,)  # one shard: its model and data


def _trace(threads: int, steps: int) -> tuple[list[tuple[np.ndarray, ...]], int]:
    """6 pairs in 3 shards: the teacher docks; ended rows press down onto their decks (no weld at capture), two are
    latched at step 200, two restarted at step 220."""
    cfg = _cfg(2, threads, **{"rigid_world.weld_on_capture": False})
    w = RigidRecoveryWorld(6, cfg, seed=3, difficulty=0.3)
    assert w.threads == threads
    teacher = TeacherController(cfg.autonomy)
    obs = w.reset()
    out = []
    successes = 0
    for k in range(steps):
        a = teacher.act(obs)
        a[w.ended] = (0.0, 0.0, -0.5)
        if k == 200:
            w._weld(np.array([2, 5]), seat=True)
        if k == 220:
            w._reset_rows(np.array([1, 4]))
        res = w.step(a)
        obs = res.obs
        successes += int((res.outcome == Outcome.SUCCESS).sum())
        out.append((w.qpos.copy(), w.qvel.copy(), w.qfrc.copy(), res.reward.copy(), res.obs.copy(), w.captured()))
    assert w.contacts.touched.sum() >= 4 and w.captured()[[2, 5]].all()
    w.close()
    return out, successes


def test_results_are_bit_identical_for_any_thread_count() -> None:
    """300 control steps (15 s) of 6 pairs in 3 shards, with touchdowns, captures, latches and resets:
    serial and 2 threads (one of them stepping two shards) give the same bits."""
    ref, successes = _trace(1, 300)
    assert successes >= 3
    for threads in (2,):
        got, successes_t = _trace(threads, 300)
        assert successes_t == successes
        for k, (a, b) in enumerate(zip(ref, got, strict=True)):
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y, err_msg=f"threads={threads}, step {k}")


def test_contacts_are_reported_in_the_right_row_of_the_right_shard() -> None:
    """A hard touchdown of row 1 (the second of three one-pair shards) is its own contact outcome only."""
    w = RigidRecoveryWorld(3, _cfg(1, threads=3, **{"rigid_world.gate_enabled": False}), seed=0, difficulty=0.0)
    w.seat_child(np.arange(3))
    w.qpos[:, 1, 2] += 1.0
    w.qvel[1, 1, 2] = -1.2
    w.k_dw[:] = 0.0
    action = np.zeros((3, 3))
    action[1, 2] = -1.0
    for _ in range(40):
        res = w.step(action)
        if 1 in res.done_rows:
            fields = {k: v[list(res.done_rows).index(1)] for k, v in res.episodes.items()}
            break
    else:
        raise AssertionError("row 1 did not touch down")
    assert fields["contact_hard"] == 1.0 and fields["impact_speed_m_s"] > w.cfg.success.vertical_speed_max_m_s
    assert not w.contacts.touched[[0, 2]].any()
    w.close()


def test_a_mujoco_reset_faults_only_its_shards_rows() -> None:
    """MuJoCo resets a model whose accelerations blow up (mjWARN_BADQACC): that shard's episodes become
    numerical faults, the other shards' run on."""
    w = RigidRecoveryWorld(6, _cfg(2, threads=2), seed=1, difficulty=0.0)
    w.extra_force_C[3] = (0.0, 0.0, 1e12)  # row 3: shard 1
    res = w.step(np.zeros((6, 3)))
    assert res.outcome[[2, 3]].tolist() == [Outcome.NUMERICAL_FAULT] * 2
    assert (res.outcome[[0, 1, 4, 5]] == Outcome.RUNNING).all()
    assert np.isfinite(res.obs).all()
    assert [sh.resets for sh in w.shards] == [0, 1, 0]
    w.extra_force_C[:] = 0.0
    res = w.step(np.zeros((6, 3)))
    assert (res.outcome == Outcome.RUNNING).all() and w.ended.tolist() == [False, False, True, True, False, False]
    w.close()
