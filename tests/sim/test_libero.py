"""LiberoSim and the scripted expert against a real LIBERO env (offline; one env for the module,
~20 s to build). The observation is checked against values computed here from raw robosuite state."""

from __future__ import annotations

import gc
import threading
import time
import weakref

import numpy as np
import pytest
import torch

from core.sim.libero import LiberoSim
from core.sim.scripted import ScriptedExpert, run_expert

SIZE = 128  # smaller images keep the renders cheap; the format does not depend on the size


@pytest.fixture(scope="module")
def sim(libero_assets):
    # max_steps 400: the slow expert (speed 0.5) needs ~300 steps, more than LeRobot's 280 for the suite.
    s = LiberoSim("libero_object", task=0, init=0, seed=0, image_size=SIZE, max_steps=400)
    yield s
    s.close()


def test_observation_format(sim):
    sim.reset(init=0)
    obs = sim.observation(render=True)
    for cam in ("image", "image2"):
        img = obs[f"observation.images.{cam}"]
        assert img.shape == (1, 3, SIZE, SIZE) and img.dtype == torch.float32
        assert 0.0 <= img.min() and img.max() <= 1.0
        assert img.std() > 0.05, "image looks blank"
    assert obs["observation.state"].shape == (1, 8) and obs["observation.state"].dtype == torch.float32
    assert obs["task"] == ["pick up the alphabet soup and place it in the basket"] == [sim.instruction]
    frame = sim.frame(render=False)
    assert frame["observation.images.image"].shape == (SIZE, SIZE, 3) and frame["observation.images.image"].dtype == np.uint8
    assert frame["observation.state"].shape == (8,)


def test_state_and_images_match_raw_robosuite(sim):
    from robosuite.utils.transform_utils import quat2axisangle

    sim.reset(init=0)
    for _ in range(3):
        sim.step(np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.1, 1.0]))
    obs = sim.observation(render=True)
    raw = sim._rs._get_observations()  # robosuite's own observables (cameras are off)
    expected = np.concatenate([raw["robot0_eef_pos"], quat2axisangle(raw["robot0_eef_quat"]), raw["robot0_gripper_qpos"]])
    np.testing.assert_allclose(obs["observation.state"][0].numpy(), expected, atol=1e-5)
    # LIBERO's cameras render upside down; the policy gets them rotated by 180° (H and W flipped).
    for cam, mj_cam in (("image", "agentview"), ("image2", "robot0_eye_in_hand")):
        direct = sim._rs.sim.render(camera_name=mj_cam, width=SIZE, height=SIZE)
        want = torch.from_numpy(direct[::-1, ::-1].copy()).permute(2, 0, 1).float() / 255
        torch.testing.assert_close(obs[f"observation.images.{cam}"][0], want)


def test_render_false_reuses_last_images_without_rendering(sim):
    sim.reset(init=0)
    first = sim.observation(render=True)
    n = sim.render_count
    t = time.perf_counter()
    for _ in range(5):
        sim.step(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]))
        obs = sim.observation(render=False)
    cheap = (time.perf_counter() - t) / 5
    assert sim.render_count == n
    torch.testing.assert_close(obs["observation.images.image"], first["observation.images.image"])
    assert not torch.equal(obs["observation.state"], first["observation.state"])  # state is fresh
    t = time.perf_counter()
    sim.observation(render=True)
    rendered = time.perf_counter() - t
    assert sim.render_count == n + 1
    assert cheap < rendered, (cheap, rendered)  # a step without render beats a render alone


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(suite="libero_99"), r"suite='libero_99'.*libero_spatial, libero_object, libero_goal, libero_10"),
        (dict(task=10), r"task=10.*\[0, 9\]"),
        (dict(init=50), r"init=50.*\[0, 49\]"),
        (dict(seed=-1), r"seed=-1.*\[0, 4294967295\]"),
        (dict(cameras=("image", "image3")), r"cameras=.*image3"),
    ],
)
def test_bad_arguments_raise_before_building(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LiberoSim(**kwargs)


def test_bad_reset_and_action(sim):
    with pytest.raises(ValueError, match=r"init=99.*\[0, 49\]"):
        sim.reset(init=99)
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        sim.step(np.array([0, 0, np.nan, 0, 0, 0, 0]))


def test_same_seed_and_init_give_identical_trajectories(sim):
    actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 7))

    def rollout(init):
        sim.reset(init=init, seed=3)
        out = []
        for a in actions:
            sim.step(a)
            out.append(sim.qpos)
        return np.array(out)

    a, b = rollout(1), rollout(1)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, rollout(2))


def test_state_accessors(sim):
    data = sim.mj_data
    sim.reset(init=0)
    assert sim.mj_data is not data  # reset rebuilds the MuJoCo model and data
    poses = sim.body_poses()
    assert len(poses) == sim.mj_model.nbody and "alphabet_soup_1_main" in poses
    pos, quat = poses["world"]
    assert pos.shape == (3,) and quat.shape == (4,)
    objs = sim.object_poses()
    assert set(sim.objects_of_interest) <= set(objs)
    np.testing.assert_allclose(objs["alphabet_soup_1"][0], poses["alphabet_soup_1_main"][0])
    # The embedded policy's privileged state: object and basket point relative to the gripper.
    env = sim.environment_state()
    assert env.shape == (6,) and env.dtype == np.float32
    np.testing.assert_allclose(env[:3], objs["alphabet_soup_1"][0] - sim.eef_pos, atol=1e-5)
    np.testing.assert_allclose(env[3:], sim.receptacle_point() - sim.eef_pos, atol=1e-5)
    assert np.linalg.norm(sim.receptacle_point()[:2] - objs["basket_1"][0][:2]) < 0.05
    assert sim.eef_pos.shape == (3,) and sim.qpos.shape == (sim.mj_model.nq,)
    assert sim.gripper_opening > 0.9  # LIBERO starts with the gripper open
    for _ in range(12):
        sim.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))  # +1 closes
    assert sim.gripper_opening < 0.1


def test_rendering_from_another_thread_is_refused(sim):
    errors = []
    worker = threading.Thread(target=lambda: errors.append(_catch(lambda: sim.observation(render=True))))
    worker.start()
    worker.join()
    assert isinstance(errors[0], RuntimeError) and "thread" in str(errors[0])


def _image(s):
    return s.observation(render=True)["observation.images.image"]


def test_hard_reset_keeps_the_render_context_and_renders_as_robosuite_reset_does(sim):
    ctx = sim._rs.sim._render_context_offscreen
    sim.reset(init=1)
    assert sim._rs.sim._render_context_offscreen is ctx  # the model and data are new, the context is not
    assert ctx.sim is sim._rs.sim and ctx.model is sim._rs.sim.model and ctx.data is sim._rs.sim.data
    kept, old = _image(sim), weakref.ref(ctx)
    del ctx  # a context still referenced is freed later, in whichever GL context is current then
    sim._rs.keep_render_context = False
    try:
        sim.reset(init=1)  # robosuite's own: the old context freed, a fresh one built, the scene uploaded again
    finally:
        sim._rs.keep_render_context = True
    assert old() is None and sim._rs.sim._render_context_offscreen is not None
    assert kept.std() > 0.05 and torch.equal(_image(sim), kept)


def test_kept_render_context_leaves_the_physics_as_robosuite_reset_does(sim):
    """Against robosuite's own hard reset on a second sim (keep_render_context off), in the same thread: the
    state after reset and 20 steps is bit-equal, and neither sim's reset, close or garbage collection blanks
    the other's images."""
    reference = LiberoSim("libero_object", task=0, init=0, seed=0, image_size=SIZE, cameras=("image",), max_steps=400)
    try:
        reference._rs.keep_render_context = False
        actions = np.random.default_rng(1).uniform(-1, 1, size=(20, 7))
        states = []
        for s in (sim, reference):
            s.reset(init=2, seed=4)  # the reference's reset frees its old context while sim's is current
            for a in actions:
                s.step(a)
            d = s._rs.sim.data
            states.append((d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy()))
        for x, y in zip(*states):
            np.testing.assert_array_equal(x, y)
        before = _image(sim)
        assert _image(reference).std() > 0.05 and torch.equal(_image(sim), before)
    finally:
        reference.close()
    assert torch.equal(_image(sim), before)  # closing a sim frees its context in its own GL context
    stray = LiberoSim("libero_object", task=0, init=0, seed=0, image_size=SIZE, cameras=("image",))
    assert torch.equal(_image(sim), before) and _image(stray).std() > 0.05
    del stray  # never closed: its context goes with a garbage collection, in its own GL context too
    gc.collect()
    assert torch.equal(_image(sim), before)


def _catch(fn):
    try:
        fn()
    except Exception as e:  # noqa: BLE001 - handed back to the test thread
        return e
    return None


@pytest.mark.slow  # five full scripted episodes (1-1.5 min): make test-all
def test_scripted_expert_succeeds_on_five_inits(sim):
    """The expert whose demonstrations trained the embedded policy, on 5 of the task's init states (all 20
    and its manners are in the slow test below)."""
    results = [run_expert(sim, init=i) for i in range(5)]
    assert all(r["success"] for r in results), results
    assert max(r["steps"] for r in results) < 250


def test_expert_validates_manner(sim):
    with pytest.raises(ValueError, match="speed"):
        ScriptedExpert(sim, speed=5.0)
    with pytest.raises(ValueError, match="lift_height"):
        ScriptedExpert(sim, lift_height=2.0)


@pytest.mark.slow
def test_scripted_expert_success_rate_and_manner(sim):
    results = [run_expert(sim, init=i) for i in range(20)]
    assert sum(r["success"] for r in results) >= 18, results
    slow, quick = (run_expert(sim, init=3, speed=s) for s in (0.5, 1.5))
    assert slow["success"] and quick["success"]
    assert quick["mean_disp"] > 1.5 * slow["mean_disp"]
    low, high = (run_expert(sim, init=3, lift_height=h) for h in (0.15, 0.25))
    assert low["success"] and high["success"]
    assert high["max_height_carry"] > low["max_height_carry"] + 0.08


def test_object_words_and_named_word():
    from core.sim.objects import GROCERIES, named_word, object_word

    assert object_word("alphabet_soup_1") == "alphabet soup" and object_word("basket_1") == "basket"
    assert object_word("milk") == "milk"
    words = [object_word(g) for g in GROCERIES]
    assert named_word("Quickly pick up the Milk, and place it", words) == "milk"
    assert named_word("pick up the tomato sauce", words) == "tomato sauce"
    assert named_word("pick up the milkshake", words) is None  # whole words only
    assert named_word("move it", words) is None


def test_instruct_names_the_goal_object(sim):
    assert sim.graspables == ["alphabet_soup_1", "salad_dressing_1", "cream_cheese_1", "milk_1", "tomato_sauce_1",
                              "butter_1"]
    try:
        assert sim.instruct("slowly pick up the milk and place it in the basket") == "milk_1"
        assert sim.instruction == "slowly pick up the milk and place it in the basket"
        sim.reset(init=0)
        assert sim.named == "milk_1" and sim.placed() is None and not sim.success
        assert sim.instruct("pick up the ketchup and place it in the basket") is None
        assert sim.absent_word(sim.instruction) == "ketchup"
        assert sim.absent_word("pick up the milk") is None
    finally:
        assert sim.instruct(None) == "alphabet_soup_1"
    assert sim.instruction == "pick up the alphabet soup and place it in the basket"


def test_observation_carries_object_offsets_for_evaluation_only(sim, tiny_model):
    """Every graspable's offset from the gripper rides along under OFFSETS_KEY (for `toward:OBJ`); the policy's
    pre-processor drops it, so what a model is fed is the same with or without it."""
    from core.sim.objects import OFFSETS_KEY, swap_object

    sim.reset(init=0)
    obs = sim.observation(render=True)
    offsets = obs[OFFSETS_KEY]
    assert list(offsets) == sim.graspables
    poses = sim.object_poses()
    for name, off in offsets.items():
        np.testing.assert_allclose(off, poses[name][0] - sim.eef_pos, atol=1e-6)
    fed = tiny_model.prepare(obs)
    assert not any(OFFSETS_KEY in str(k) for k in fed)
    bare = tiny_model.prepare({k: v for k, v in obs.items() if k != OFFSETS_KEY})
    assert fed.keys() == bare.keys()
    assert swap_object("quickly pick up the Alphabet Soup and place it", "milk") == "quickly pick up the milk and place it"
    with pytest.raises(ValueError, match="names no libero_object grocery"):
        swap_object("open the drawer", "milk")


def test_image_points_follow_the_gripper_in_the_policy_image(sim):
    """Labels for the vision tower: every object of the scene is in view at the start, and when the
    gripper rises the point moves up the image as the policy reads it (a wrong flip would move it down)."""
    sim.reset(init=0)
    start = sim.image_points("image")
    assert set(start) == {*sim.graspables, "basket_1", "eef"}
    assert all(0 <= v <= 1 for p in start.values() for v in p)
    for _ in range(15):
        sim.step(np.array([0, 0, 1.0, 0, 0, 0, -1.0]))
    up = sim.image_points("image")["eef"]
    assert up[1] < start["eef"][1] - 0.02
    assert abs(up[0] - start["eef"][0]) < 0.05
    others = {n: p for n, p in sim.image_points("image").items() if n != "eef"}
    assert all(np.allclose(others[n], start[n], atol=0.01) for n in others)  # nothing else moved


def test_image_points_of_the_wrist_camera_ride_with_the_gripper(sim):
    """The wrist camera's labels: the gripper stays where the wrist image shows it (bottom centre) wherever the
    arm goes, the scene's points draw towards the image centre as the camera rises (perspective), and the
    object the expert grasps ends between the fingers."""
    sim.reset(init=0)
    start = sim.image_points("image2")
    assert start["eef"][0] == pytest.approx(0.5, abs=0.05) and start["eef"][1] > 0.7
    for _ in range(15):
        sim.step(np.array([0, 0, 1.0, 0, 0, 0, -1.0]))
    up = sim.image_points("image2")
    assert np.allclose(up["eef"], start["eef"], atol=0.01)
    seen = [n for n in sim.graspables if all(0 <= v <= 1 for v in start[n])]
    assert seen and all(np.linalg.norm(up[n] - 0.5) < np.linalg.norm(start[n] - 0.5) for n in seen)
    sim.reset(init=0)
    expert = ScriptedExpert(sim, obj="milk_1")
    far = np.linalg.norm(sim.image_points("image2")["milk_1"] - start["eef"])
    while (action := expert.act())[6] < 0:  # open until the grasp
        sim.step(action)
    near = np.linalg.norm(sim.image_points("image2")["milk_1"] - sim.image_points("image2")["eef"])
    assert near < 0.1 < far


def test_expert_refuses_an_object_the_scene_lacks(sim):
    with pytest.raises(ValueError, match=r"obj='ketchup_1' is invalid: expected one of this scene's alphabet_soup_1"):
        ScriptedExpert(sim, obj="ketchup_1")


@pytest.mark.slow  # one scripted episode per object (~1 min): make test-all
def test_expert_places_the_object_the_instruction_names(sim):
    try:
        for obj in ("milk_1", "butter_1"):
            r = run_expert(sim, init=0, obj=obj)
            assert r["success"] and r["placed"] == obj == sim.named, r
    finally:
        sim.instruct(None)
