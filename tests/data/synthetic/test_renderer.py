"""The synthetic world: geometric consistency, determinism, content, noisy labels."""

import functools

import numpy as np
import pytest

from sdjax import geometry as G
from sdjax import sampling
from sdjax import semantics as sem
from sdjax.data.synthetic.dataset import SPLIT_SEEDS, SplitSpec, SyntheticDrive, make_split
from sdjax.data.synthetic.noise import noisy_semantics
from sdjax.data.synthetic.world import WorldConfig, make_world

H, W = 128, 416


@functools.lru_cache(maxsize=None)
def _drive(seed=1, trajectory="procedural"):
    return SyntheticDrive(seed, 8, H, W, trajectory=trajectory, semantic_noise=0.0)


def _warp_check(drive, tgt, src):
    t, s = drive.frame(tgt), drive.frame(src)
    T = np.asarray(G.compose(G.se3_inverse(drive.world.T_w_c[src]), drive.world.T_w_c[tgt]))
    uv, pts, valid = G.reproject(np.where(t["sky"], np.float32(1.0), t["depth"]), T, drive.K)
    warped, inb = sampling.bilinear(s["rgb"], uv)
    d_src, _ = sampling.bilinear(s["depth"][..., None], uv)
    labels, _ = sampling.nearest(s["semantics_exact"], uv)
    dyn_src, _ = sampling.nearest(s["dynamic"].astype(np.int32), uv)
    z = np.asarray(pts[..., 2])
    visible = np.abs(np.asarray(d_src[..., 0]) - z) < 0.02 * z  # not occluded in the source
    usable = np.asarray(valid & inb) & ~t["sky"]
    # Away from silhouettes: a pixel there mixes two surfaces, differently in each frame.
    log_d = np.log(np.where(t["sky"], 1e3, t["depth"]))
    edge = np.zeros_like(usable)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        step = np.abs(log_d - np.roll(log_d, (dy, dx), axis=(0, 1))) > 0.05
        edge |= step | np.roll(step, (-dy, -dx), axis=(0, 1))
    static = usable & visible & ~edge & ~t["dynamic"] & (np.asarray(dyn_src) == 0)
    err_warped = np.abs(np.asarray(warped) - t["rgb"]).mean(-1)
    err_plain = np.abs(s["rgb"] - t["rgb"]).mean(-1)
    return static, usable & t["dynamic"], err_warped, err_plain, np.asarray(labels) == t["semantics_exact"]


@pytest.mark.parametrize("seed,trajectory", [(1, "procedural"), (2, "procedural"), (3, "kitti:09")])
def test_exact_depth_and_pose_reconstruct_static_pixels_but_not_moving_cars(seed, trajectory):
    d = _drive(seed, trajectory)
    static, moving, err_w, err_p, agree = _warp_check(d, 4, 5)
    assert static.mean() > 0.4
    # Measured 0.05-0.12 (docs/world.md); what remains is the filtered texture of lane lines and
    # grout, whose footprint, and so whose look, changes with distance, as a camera's does.
    assert err_w[static].mean() < 0.15 * err_p[static].mean()
    assert agree[static].mean() > 0.99
    assert moving.sum() > 50, "a moving car should be in view"
    assert err_w[moving].mean() > 3 * err_w[static].mean()


def test_same_seed_is_bit_identical_and_seeds_differ():
    a = SyntheticDrive(7, 4, 32, 96, semantic_noise=0.5)[0]
    b = SyntheticDrive(7, 4, 32, 96, semantic_noise=0.5)[0]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    c = SyntheticDrive(8, 4, 32, 96, semantic_noise=0.5)[0]
    assert not np.array_equal(a["images"], c["images"])


@pytest.mark.parametrize("seed,trajectory", [(11, "procedural"), (12, "procedural"), (13, "kitti:10"), (14, "kitti:04")])
def test_every_frame_has_the_street_and_moving_cars_show(seed, trajectory):
    d = SyntheticDrive(seed, 6, 64, 208, trajectory=trajectory, semantic_noise=0.0)
    dynamic_pixels = 0
    for i in range(d.length):
        f = d.frame(i)
        present = set(np.unique(f["semantics_exact"]).tolist())
        assert {sem.ROAD, sem.SIDEWALK, sem.BUILDING, sem.CAR} <= present, (i, present)
        assert np.all(f["depth"][f["sky"]] == 0.0) and np.all(f["depth"][~f["sky"]] > 0)
        assert f["rgb"].dtype == np.float32 and f["rgb"].min() >= 0 and f["rgb"].max() <= 1
        dynamic_pixels += f["dynamic"].sum()
        assert np.all(f["semantics_exact"][f["dynamic"]] == sem.CAR)
    assert dynamic_pixels > 0
    still = SyntheticDrive(seed, 3, 64, 208, trajectory=trajectory, cars_ahead=0, cars_oncoming=0)
    assert not any(still.frame(i)["dynamic"].any() for i in range(3))


def test_snippet_poses_and_shapes():
    d = _drive()
    s = d[2]
    assert s["images"].shape == (3, H, W, 3) and s["semantics"].shape == (3, H, W)
    T = d.world.T_w_c
    np.testing.assert_allclose(s["T_src_tgt"][1] @ np.linalg.inv(T[3]) @ T[4], np.eye(4), atol=1e-5)  # T_4_3
    assert len(d) == 6
    speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert np.all((speed > 0.7) & (speed < 1.4))  # about 1 m per frame
    np.testing.assert_allclose(d.world.ground_y, 1.65)


def test_splits_have_disjoint_seeds():
    spec = SplitSpec(drives=2, length=3, height=16, width=48)
    seeds = {name: {d.seed for d in make_split(name, spec)} for name in SPLIT_SEEDS}
    assert not (seeds["train"] & seeds["val"] or seeds["train"] & seeds["test"] or seeds["val"] & seeds["test"])
    with pytest.raises(ValueError, match="split"):
        make_split("holdout", spec)


def test_noisy_semantics_looks_like_a_network_and_keeps_the_truth():
    labels = _drive().frame(3)["semantics_exact"]
    np.testing.assert_array_equal(noisy_semantics(labels, strength=0.0, seed=0), labels)
    noisy = noisy_semantics(labels, strength=1.0, seed=0)
    changed = (noisy != labels).mean()
    assert 0.01 < changed < 0.2
    np.testing.assert_array_equal(noisy, noisy_semantics(labels, strength=1.0, seed=0))
    assert set(np.unique(noisy).tolist()) <= set(range(19))
    # Errors sit near boundaries or are confusions with a similar class.
    d = SyntheticDrive(1, 3, 64, 208, semantic_noise=0.8)
    f = d.frame(1)
    assert (f["semantics"] != f["semantics_exact"]).any()


@pytest.mark.parametrize("kwargs,match", [
    ({"length": 2}, "WorldConfig.length"),
    ({"speed": 0.0}, "WorldConfig.speed"),
    ({"trajectory": "lidar"}, "WorldConfig.trajectory"),
    ({"cars_ahead": -1}, "WorldConfig.cars_ahead"),
])
def test_bad_world_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        WorldConfig(**kwargs)


def test_bad_trajectory_and_indices():
    with pytest.raises(ValueError, match="kitti:77"):
        make_world(WorldConfig(length=5, trajectory="kitti:77"), 0)
    with pytest.raises(ValueError, match="kitti:04 has 271 frames"):
        make_world(WorldConfig(length=300, trajectory="kitti:04"), 0)
    d = SyntheticDrive(1, 4, 16, 48)
    with pytest.raises(IndexError, match="snippet 2 outside 0..1"):
        d[2]
    with pytest.raises(ValueError, match="at least 8 x 8"):
        SyntheticDrive(1, 4, 4, 48)


def _horizontal_steps(T):
    """Per-frame distances on the ground plane and headings (of the optical axis, from the
    first frame's) of a trajectory's camera, y pointing down."""
    heading = np.unwrap(np.arctan2(T[:, 0, 2], T[:, 2, 2]))
    return np.linalg.norm(np.diff(T[:, [0, 2], 3], axis=0), axis=1), heading - heading[0]


def _vertical_angle(T):
    """Degrees above (< 0) or below the optical axis that the camera travels, per pair
    that moves at least 0.1 m."""
    rel = np.linalg.inv(T[:-1]) @ T[1:]
    t = rel[:, :3, 3][np.linalg.norm(rel[:, :3, 3], axis=1) > 0.1]
    return np.degrees(np.arctan2(t[:, 1], np.abs(t[:, 2])))


def test_kitti_motion_follows_a_segment_of_the_splits_sequences():
    from sdjax.data.synthetic.dataset import KITTI_MOTION, kitti_segment
    from sdjax.data.synthetic.world import load_kitti_poses

    spec = SplitSpec(drives=12, length=30, height=8, width=8)
    for split in ("train", "test"):
        drives = make_split(split, spec, motion="kitti")
        names = {d.config.trajectory.split(":")[1] for d in drives}
        assert names <= set(KITTI_MOTION[split]) and len(names) > 1, names
        for d in drives[:3]:
            real = load_kitti_poses(d.config.trajectory.split(":")[1])[d.config.kitti_start:][:30]
            (speed, heading), (speed_real, heading_real) = _horizontal_steps(d.world.T_w_c), _horizontal_steps(real)
            np.testing.assert_allclose(speed, speed_real, atol=1e-4)
            np.testing.assert_allclose(heading, heading_real, atol=1e-6)
            np.testing.assert_allclose(d.world.T_w_c[:, 1, 3], 0.0, atol=1e-9)  # on the plane
    assert set(KITTI_MOTION["train"]).isdisjoint(KITTI_MOTION["test"])  # the paper's split
    # Seeded: the same drive follows the same segment; procedural drives are untouched.
    assert kitti_segment("train", 100_003, 30) == kitti_segment("train", 100_003, 30)
    assert make_split("train", spec)[0].config.trajectory == "procedural"
    with pytest.raises(ValueError, match="motion"):
        make_split("train", spec, motion="lidar")
    with pytest.raises(ValueError, match="drop `trajectory`"):
        make_split("train", spec, motion="kitti", trajectory="kitti:09")
    with pytest.raises(ValueError, match="longer than KITTI sequence 10 \\(1201 frames\\)"):
        make_split("test", SplitSpec(drives=1, length=1300, height=8, width=8), motion="kitti")


def test_kitti_motion_travels_along_the_optical_axis_as_a_car_on_its_road_does():
    from sdjax.data.synthetic.world import load_kitti_poses

    # KITTI 09's hills, laid onto the flat world without the road's slope taken out of the
    # camera's pitch (the height dropped, the pitch and roll kept from the first frame),
    # send the camera travelling several degrees off its axis: no car on a road does.
    real = load_kitti_poses("09")[194:344]
    naive = np.linalg.inv(real[0]) @ real
    naive[:, 1, 3] = 0.0
    assert np.abs(_vertical_angle(naive)).max() > 6.0
    # The world keeps only the car's own pitching: within two degrees of the axis on every
    # drive, and on the held-out drives no further off it than the real camera strays from
    # its mounting angle on the same frames.
    held_out = make_split("test", SplitSpec(drives=2, length=150, height=8, width=8), motion="kitti")
    train = make_split("train", SplitSpec(drives=12, length=24, height=8, width=8), motion="kitti")
    assert held_out[0].config.kitti_start == 194
    for d in held_out + train:
        angle = _vertical_angle(d.world.T_w_c)
        assert np.abs(angle).max() < 2.0 and abs(angle.mean()) < 0.75, (d.config, angle.min(), angle.max())
    for d in held_out:
        start = d.config.kitti_start
        mounted = _vertical_angle(load_kitti_poses(d.config.trajectory[6:])[start:start + d.length])
        assert np.abs(_vertical_angle(d.world.T_w_c)).max() < np.abs(mounted - np.median(mounted)).max(), d.config


def test_kitti_motion_spans_the_turns_and_both_test_sequences():
    from sdjax.data.synthetic.dataset import _segment_turn, kitti_segment
    from sdjax.data.synthetic.world import load_kitti_poses

    spec = SplitSpec(drives=6, length=24, height=8, width=8)
    turn = [float(_segment_turn(d.world.T_w_c, 24)[0]) for d in make_split("train", spec, motion="kitti")]
    # Drive i from the i-th sixth of KITTI's segments by turn rate: increasing, and the
    # last one turns more than five in six of every segment of 00-08.
    every = np.concatenate([_segment_turn(load_kitti_poses(f"{i:02d}"), 24) for i in range(9)])
    assert turn == sorted(turn) and turn[-1] > np.quantile(every, 5 / 6) > turn[0], turn
    # A uniform draw of six is mostly straight road: the stratified one is not.
    assert np.mean(turn) > np.mean([_segment_turn(load_kitti_poses(s["trajectory"][6:])[s["kitti_start"]:][:24], 24)[0]
                                    for s in (kitti_segment("train", 100_000 + i, 24) for i in range(6))])
    held_out = make_split("test", SplitSpec(drives=4, length=150, height=8, width=8), motion="kitti")
    assert [d.config.trajectory for d in held_out] == ["kitti:09", "kitti:10"] * 2
    with pytest.raises(ValueError, match="follows sequences \\['09', '10'\\], got '04'"):
        kitti_segment("test", 1, 24, sequence="04")
    with pytest.raises(ValueError, match="stratum"):
        kitti_segment("train", 1, 24, stratum=(6, 6))
