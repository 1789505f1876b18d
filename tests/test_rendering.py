"""Off-screen rendering of a real robosuite scene on this machine (MUJOCO_GL=egl)."""

from types import SimpleNamespace

import numpy as np
import pytest
import robosuite

from neupro_gym.envs.rendering import (
    GEOM,
    RENDER_TRIES,
    RenderError,
    bounding_boxes,
    instance_segmentation,
    render_depth_ids,
    render_view,
)


@pytest.fixture(scope="module")
def lift(rendered_lift):
    return rendered_lift


def test_lift_frame_has_rgb_depth_and_the_cube_in_the_segmentation(lift):
    view = render_view(lift.sim, "agentview", 128)
    assert view.rgb.shape == (128, 128, 3) and view.rgb.dtype == np.uint8
    assert view.rgb.std() > 10, "blank frame"
    assert np.isfinite(view.depth).all() and 0.1 < np.median(view.depth) < 5.0  # metres
    labels, names = instance_segmentation(lift.model, view.geom_ids)
    cube = names.index("cube") + 1
    assert (labels == cube).sum() > 20
    x0, y0, x1, y1 = bounding_boxes(labels)[cube]
    assert 0 <= x0 < x1 <= 128 and 0 <= y0 < y1 <= 128


def test_depth_matches_the_geom_ids_pixel_for_pixel(lift):
    """A view's depth is the segmentation pass's: what the wrapper's depth-only frames see, and
    never the background's depth at an object's edge (the multisampled RGB pass's)."""
    view = render_view(lift.sim, "agentview", 128)
    depth, geom_ids = render_depth_ids(lift.sim, "agentview", 128)
    assert np.array_equal(view.geom_ids, geom_ids)
    assert np.array_equal(view.depth, depth)


def test_segmentation_matches_robosuite_observation(lift):
    """Our vectorised mapping gives robosuite's own instance segmentation, right side up."""
    env = robosuite.make(
        "Lift",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=True,
        use_camera_obs=True,
        camera_names="agentview",
        camera_heights=64,
        camera_widths=64,
        camera_segmentations="instance",
    )
    obs = env.reset()
    ours, _ = instance_segmentation(env.model, render_view(env.sim, "agentview", 64).geom_ids)
    theirs = obs["agentview_segmentation_instance"][..., 0]
    if robosuite.macros.IMAGE_CONVENTION == "opengl":
        theirs = theirs[::-1]
    # ours is not multisampled: robosuite's resolves four samples at an edge, whose colour can
    # decode to a neighbour's id; inside the objects the two agree
    assert (ours == theirs).mean() > 0.985
    for label in np.unique(theirs):  # thin parts (finger pads) lose most to blended edges
        assert 0.75 < (ours == label).sum() / (theirs == label).sum() < 1.33, label
    env.close()


class _ReadBacks:
    """A simulator's render calls, without GL: an all-geom-7 frame at normalised depth 0.5,
    whose first ``bad`` depth read-backs come back garbled (GL read-backs rarely do: NaN or
    4.6e19 where nothing was written)."""

    model = SimpleNamespace(
        stat=SimpleNamespace(extent=1.0),
        vis=SimpleNamespace(map=SimpleNamespace(znear=0.01, zfar=50.0)),
    )

    def __init__(self, bad: int):
        self.bad, self.calls = bad, 0

    def render(self, camera_name, width, height, depth, segmentation):
        self.calls += 1
        seg = np.zeros((height, width, 2), np.int32)
        seg[..., 0], seg[..., 1] = GEOM, 7
        z = np.full((height, width), 0.5, np.float32)
        if self.bad:
            self.bad -= 1
            z[3, 5] = np.nan if self.bad % 2 else 4.6e19
        return seg, z


def test_a_garbled_depth_read_back_is_rendered_again():
    sim = _ReadBacks(bad=RENDER_TRIES - 1)
    depth, geom_ids = render_depth_ids(sim, "agentview", 8)
    assert sim.calls == RENDER_TRIES and (geom_ids == 7).all()
    near, far = 0.01, 50.0
    np.testing.assert_allclose(depth, near / (1.0 - 0.5 * (1.0 - near / far)), rtol=1e-6)
    with pytest.raises(RenderError, match=r"'agentview'.*out of \[0, 1\]"):
        render_depth_ids(_ReadBacks(bad=RENDER_TRIES), "agentview", 8)


def test_collision_passes_label_the_same_objects_with_collision_geoms_only(lift):
    """The collision pass draws group 0 alone, so every labelled pixel is a collision geom, and
    each instance covers about the pixels it covers in the visual pass at the same depth."""
    from neupro_gym.envs import scene_objects
    from neupro_gym.envs.rendering import object_segmentation

    registry = scene_objects(lift)
    geoms = [registry[n].geom_ids for n in registry]
    views = {p: render_depth_ids(lift.sim, "agentview", 128, p) for p in ("visual", "collision")}
    depth, ids = views["collision"]
    drawn = np.unique(ids[ids >= 0])
    assert len(drawn) and (lift.sim.model.geom_group[drawn] == 0).all()
    labels = {p: object_segmentation(v[1], geoms) for p, v in views.items()}
    compared = 0
    for k, name in enumerate(registry, start=1):
        a, b = labels["visual"] == k, labels["collision"] == k
        if a.sum() < 100:  # the unseeded reset leaves the arm's edge of the view at ~50 pixels
            continue
        compared += 1
        assert (a & b).sum() / (a | b).sum() > 0.8, name
        assert np.median(np.abs(views["visual"][0] - depth)[a & b]) < 0.01, name
    assert compared, "no instance covers 100 pixels of agentview"


def test_collision_passes_leave_the_envs_own_renders_as_they_were(lift):
    before = render_view(lift.sim, "agentview", 96)
    render_depth_ids(lift.sim, "frontview", 160, "collision")  # a larger buffer, another camera
    after = render_view(lift.sim, "agentview", 96)
    assert np.array_equal(before.rgb, after.rgb) and np.array_equal(before.depth, after.depth)
    with pytest.raises(ValueError, match="passes must be one of visual, collision, not 'mesh'"):
        render_depth_ids(lift.sim, "agentview", 64, "mesh")


def test_two_wrappers_and_video_frames_on_one_env_never_corrupt_a_pass():
    """Two learned wrappers share one simulator (and the demo's RGB frames are drawn between
    steps): over 500 steps every pass is finite and both read the same state identically."""
    import neupro_gym.envs.tasks  # noqa: F401  (registers the tasks)
    from neupro_gym import NeuproSafetyWrapper

    env = robosuite.make(
        "CarryPastPerson", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=False, horizon=500, ignore_done=True, seed=0,
    )  # fmt: skip
    first = NeuproSafetyWrapper(env, perception="learned")
    second = NeuproSafetyWrapper(env, perception="learned")
    try:
        first.reset(seed=0)
        first.action_space.seed(0)
        for step in range(500):
            first.step(first.action_space.sample())
            a, b = first.observer.frame(), second.observer.frame()
            for camera, view in a.views.items():
                assert np.isfinite(view.depth).all(), (step, camera)
                assert np.array_equal(view.depth, b.views[camera].depth), (step, camera)
                assert np.array_equal(view.labels, b.views[camera].labels), (step, camera)
            if step % 25 == 0:
                assert render_view(env.sim, "agentview", 256).rgb.std() > 10, step
    finally:
        first.close()


def test_an_env_freed_while_another_renders_leaves_the_others_frames_intact():
    """robosuite frees a render context's GL objects in whatever context is current; freed in
    its own context (``envs.rendering``), a garbage-collected env no longer deletes the
    framebuffers of the env that renders next (whose depth then read back NaN or -7e24)."""
    import gc

    def make():
        return robosuite.make(
            "Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
            use_camera_obs=False,
        )  # fmt: skip

    first, second = make(), make()
    first.reset()
    second.reset()
    before = render_view(second.sim, "agentview", 64)
    raw_before = second.sim.render(camera_name="agentview", width=64, height=64, depth=True)
    del first
    gc.collect()
    after = render_view(second.sim, "agentview", 64)
    raw_after = second.sim.render(camera_name="agentview", width=64, height=64, depth=True)
    assert np.array_equal(before.depth, after.depth) and np.array_equal(before.rgb, after.rgb)
    assert np.array_equal(raw_before[1], raw_after[1])  # robosuite's own pass, not made current
    second.close()
