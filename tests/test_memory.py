"""Memory stays flat: memory held over many updates of a tiny point-cloud GAILSAC, and the memory trace."""

from __future__ import annotations

import gc

import psutil
import torch as th

from sb3_gasil import GAILSAC
from sb3_gasil.experiments.callbacks import ResidentMemoryCallback

from .conftest import SMALL_CLOUD, TINY_DISC, TINY_EXTRACTOR, make_env

#: resident growth per update above which a run is taken to leak; the leak once found in the shared encoder kept
#: megabytes per update at the SAPIEN profile's size, kilobytes at this test's
LEAK_BYTES_PER_UPDATE = 16 * 1024
STEPS = 100  # env steps (one SAC update each) per measurement


def _in_use() -> int:
    """Bytes the process holds: glibc's allocated heap and mmapped blocks (``mallinfo2``), which a leak grows even
    where freed heap pages from earlier tests would hide it from the resident size; elsewhere the resident size."""
    import ctypes
    import ctypes.util

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                          "fsmblks", "uordblks", "fordblks", "keepcost")]

    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    mallinfo2 = getattr(libc, "mallinfo2", None)
    if mallinfo2 is None:
        return psutil.Process().memory_info().rss
    mallinfo2.restype = MallInfo2
    info = mallinfo2()
    return int(info.uordblks + info.hblkhd)


def _growth_per_update(model: GAILSAC) -> float:
    gc.collect()
    before, updates = _in_use(), model._n_updates
    model.learn(STEPS, reset_num_timesteps=False)
    gc.collect()
    return (_in_use() - before) / max(1, model._n_updates - updates)


def test_a_point_cloud_run_with_the_shared_encoder_and_the_bc_term_does_not_grow_per_update(cloud_demos):
    env = make_env(**SMALL_CLOUD)
    # Buffers small enough to be full (every page touched) before the measurement starts.
    model = GAILSAC("PointCloudPolicy", env, expert_demos=cloud_demos, seed=0, learning_starts=64, batch_size=16,
                    disc_batch_size=16, buffer_size=256, generated_buffer_size=256, gradient_steps=1, n_disc_updates=1, disc_train_freq=4,
                    bc_term=dict(coef=300, encoder_coef=300), disc_kwargs=TINY_DISC,
                    policy_kwargs=dict(features_extractor_kwargs=TINY_EXTRACTOR, net_arch=[32],
                                       encoder_layout="shared"))
    model.learn(200)
    model.learn(STEPS, reset_num_timesteps=False)  # warm: the allocator's pools reach their size
    clean = _growth_per_update(model)
    assert clean < LEAK_BYTES_PER_UPDATE, f"memory held grows by {clean / 1024:.1f} KB per update"
    # The measurement sees a leak of the size it guards against: 32 KB kept per update of the actor.
    kept = []
    model.actor.optimizer.register_step_post_hook(lambda *a: kept.append(th.ones(8 * 1024)))
    leaking = _growth_per_update(model)
    assert leaking > LEAK_BYTES_PER_UPDATE, f"a 32 KB-per-update leak read as {leaking / 1024:.1f} KB per update"


def test_the_memory_callback_traces_and_logs_resident_memory():
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    model = SAC("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=500, seed=0)
    model.set_logger(configure(None, []))
    trace = ResidentMemoryCallback(freq=40)
    model.learn(120, callback=trace)
    steps = [s for s, _ in trace.trace]
    assert steps == [0, 40, 80, 120, 120] and all(b > 10 * 2**20 for _, b in trace.trace)
    assert model.logger.name_to_value["memory/rss_mb"] > 10
