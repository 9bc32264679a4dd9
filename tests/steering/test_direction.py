"""The `dir:` steer, its matched random control `random-dir:` and the `target:` speed controller, on the real
embedded policy (its prefix: 16 image tokens, the instruction's tokens, 1 state token) and a real LIBERO env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.steering import apply_steers
from core.steering.spec import SpecError, format_spec, matched_control, parse_spec

CHUNK = 8  # the embedded model's n_action_steps
STEPS = 3 * CHUNK


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dir_file(embedded_model, tmp_path_factory):
    """A CAA speed direction at layers 1 and 6 from 2 synthetic frames (cheap; what it means is not tested here)."""
    from core.experiments.frames import gather_frames
    from core.analysis.directions import build_direction, save_direction

    frames = gather_frames(embedded_model, 2, synthetic=True)
    d = build_direction(embedded_model, frames, layers=[1, 6], frames_info=dict(source="synthetic"))
    return str(save_direction(d, tmp_path_factory.mktemp("dir") / "speed.safetensors"))


def resid(model, spec, layers=(0, 1, 2, 6), obs=None):
    names = [f"vlm.L{l}.resid_pre" for l in layers]
    obs = obs or model.example_observation(task="pick up the alphabet soup and place it in the basket")
    with apply_steers(model, spec), model.run_with_cache(names) as cache:
        model.run_prefix(obs)
    return {l: cache[n][0][0] for l, n in zip(layers, names)}


def test_specs_round_trip_and_bad_ones_name_the_value(dir_file):
    for s in [f"dir:L6:v={dir_file}@10[pos=text]", f"dir:L1:v={dir_file}@-5[pos=state,steps=0-16,at=resid_post]",
              f"random-dir:L6:~{dir_file}@10#3[pos=text,cov=resid]",
              f"target:1.3(dir:L1:v={dir_file}@0[pos=text])[ref=5.2,gain=5,max=15]",
              f"target:0.85(dir:L2:v={dir_file}@-5[pos=text])[max=10]"]:
        assert format_spec(parse_spec(s)) == s
    for bad, msg in [("dir:L6:fast@1", "expected e.g. dir:L6:v="), ("dir:L6:v=x@1[pos=middle]", "pos='middle'"),
                     ("random-dir:L6:~x@1", "needs '#seed'"), ("random-dir:L6:~x@1#0[cov=full]", "cov='full'"),
                     ("target:1.3(dir:L1:v=x@0)[ref=0]", "ref=0"), ("target:1.3(prompt:\"a \")[ref=5]", "with an alpha"),
                     ("target:-1(dir:L1:v=x@0)[ref=5]", "ratio=-1"), ("target:1.3(dir:L1:v=x@30)[ref=5]", "outside ±max")]:
        with pytest.raises(SpecError, match=msg.replace("(", r"\(").replace("[", r"\[")):
            parse_spec(bad)


def test_edit_changes_only_the_chosen_layer_and_positions(embedded_model, dir_file):
    from core.analysis.directions import load_direction

    m = embedded_model
    base = resid(m, None)
    layout = m.prefix_layout()
    assert layout["image"] == slice(0, 16) and layout["state"].stop - layout["state"].start == 1
    v = load_direction(dir_file).vector(6)
    for pos in ("text", "image", "state", "all"):
        out = resid(m, f"dir:L6:v={dir_file}@10[pos={pos}]")
        for l in (0, 1, 2):  # upstream of the edit: bit for bit
            assert torch.equal(out[l], base[l])
        sel = torch.zeros(base[6].shape[0], dtype=torch.bool)
        sel[slice(None) if pos == "all" else layout[pos]] = True
        assert torch.equal(out[6][~sel], base[6][~sel])  # other positions untouched
        torch.testing.assert_close(out[6][sel] - base[6][sel], (10 * v).expand(int(sel.sum()), -1),
                                   atol=1e-4, rtol=1e-4)


def test_at_resid_post_adds_the_next_layers_vector(embedded_model, tmp_path):
    """resid_post_5 is resid_pre_6, where v_6 was built: `dir:L5:…[at=resid_post]` is `dir:L6:…`, its control draws
    v_6's norm, and at a layer whose next one the file lacks it is refused, naming both layers."""
    from core.analysis.directions import Direction, save_direction
    from core.steering.kinds.random_direction import RandomDirectionSteer

    m = embedded_model
    g = torch.Generator().manual_seed(0)
    d = Direction({5: 2 * torch.randn(m.info.d_model, generator=g), 6: torch.randn(m.info.d_model, generator=g)},
                  name="r56")
    p = save_direction(d, tmp_path / "r56.safetensors")
    post = f"dir:L5:v={p}@3[pos=text,at=resid_post]"
    base, out, want = (resid(m, spec, layers=(6,))[6] for spec in (None, post, f"dir:L6:v={p}@3[pos=text]"))
    assert not torch.allclose(want, base)
    torch.testing.assert_close(out, want, atol=1e-4, rtol=1e-4)
    c = parse_spec(matched_control(parse_spec(post), 2))[0]
    assert (c.layer, c.at) == (5, "resid_post")
    assert float(c.vector(m).norm()) == pytest.approx(d.norm(6), rel=1e-5)
    assert torch.equal(c.vector(m), RandomDirectionSteer(6, str(p), 3, 2).vector(m))  # draw 2 of the scan's L6 row
    with pytest.raises(SpecError, match=r"at=resid_post of layer 6 adds v_7 .* has no layer 7: it holds layers 5..6"):
        parse_spec(f"dir:L6:v={p}@3[at=resid_post]")[0].validate(m)


def test_control_matches_the_steer_in_layer_positions_and_norm(embedded_model, dir_file):
    from core.analysis.directions import load_direction

    m = embedded_model
    steer = parse_spec(f"dir:L6:v={dir_file}@10[pos=text,steps=0-40]")[0]
    d = load_direction(dir_file)
    base, edits = resid(m, None), []
    for draw in range(3):
        c = parse_spec(matched_control([steer], draw))[0]
        assert (c.kind, c.layer, c.at, c.window, c.alpha, c.seed) == ("random_direction", 6, "resid_pre", steer.window, 10, draw)
        for cov in ("iso", "resid"):
            v = type(c)(c.layer, c.direction, c.alpha, c.seed, cov=cov).vector(m)
            assert float(v.norm()) == pytest.approx(d.norm(6), rel=1e-5)
        out = resid(m, matched_control([steer], draw))
        diff = out[6] - base[6]
        text = m.prefix_layout()["text"]
        assert torch.equal(diff[: text.start], torch.zeros_like(diff[: text.start]))  # same positions as the steer
        assert torch.equal(diff[text.stop:], torch.zeros_like(diff[text.stop:]))
        torch.testing.assert_close(diff[text].norm(dim=-1), torch.full((text.stop - text.start,), 10 * d.norm(6)),
                                   rtol=1e-3, atol=1e-3)  # the same push size
        edits.append(diff[text.start])
    assert abs(float(torch.nn.functional.cosine_similarity(edits[0], edits[1], dim=0))) < 0.5  # draws differ
    assert steer.files()["vector"][0].name == "speed.safetensors"  # provenance hashes the direction file


@pytest.fixture(scope="module")
def sim(embedded_model, libero_assets):
    from core.sim.libero import policy_sim

    s = policy_sim(embedded_model.info, "libero_object", 0, 0, seed=0)
    yield s
    s.close()


def test_alpha_zero_rollout_is_bit_identical_and_the_controller_moves_alpha(embedded_model, sim, dir_file):
    """dir: at α = 0 over a 3-chunk closed loop equals the unsteered rollout bit for bit; a target: controller
    on the same direction sets α once per chunk, records it per step, and pushes it the way the speed asks."""
    from core.experiments.rollout import run_rollout

    base = run_rollout(embedded_model, sim, None, steps=STEPS, seed=5, init=1, record_poses=False)
    r = run_rollout(embedded_model, sim, f"dir:L6:v={dir_file}@0[pos=text]", steps=STEPS, seed=5, init=1,
                    record_poses=False)
    assert r.fired == {"vlm.L6.resid_pre": STEPS // CHUNK}
    cols = [c for c in base.steps.columns if c != "hooks_fired"]
    assert base.steps[cols].equals(r.steps[cols])

    speed = 1000 * base.metrics["mean_disp"]  # mm/step: ask for twice the unsteered speed
    t = run_rollout(embedded_model, sim, f"target:2(dir:L6:v={dir_file}@0[pos=text])[ref={speed:.3f},max=12]",
                    steps=STEPS, seed=5, init=1, record_poses=False)
    alpha = t.steps["alpha"].to_numpy()
    starts = t.steps["chunk_start"].to_numpy()
    assert alpha[0] == 0 and np.all(alpha[~starts] == np.roll(alpha, 1)[~starts])  # changes only at chunk starts
    assert alpha[-1] > 0 and np.all(np.abs(alpha) <= 12)  # too slow -> more α, bounded
    assert np.isfinite(t.metrics["tracking_error"]) and t.metrics["target_speed"] == pytest.approx(2 * speed, rel=1e-3)

    # What the dashboard's what-if previews under a running controller: the inner steer at the α reached.
    from core.steering.kinds.target import as_running

    steers = parse_spec(f"target:0.5(dir:L6:v={dir_file}@0[pos=text])[ref=6];prompt:\"slowly \"")
    running = parse_spec(f"target:2(dir:L6:v={dir_file}@0[pos=text])[ref={speed:.3f},max=12]")[0]
    running.state.alpha = float(alpha[-1])
    assert format_spec(as_running(steers, [running])) == format_spec(
        [steers[0].inner.with_alpha(alpha[-1]), steers[1]])
    assert format_spec(as_running(steers, [])) == f"dir:L6:v={dir_file}@0[pos=text];prompt:\"slowly \""


def test_shipped_direction_and_the_study_sweep_fit_together():
    """assets/directions/fast_slow loads with its provenance, and the study's random_dir condition is draw d of
    its dir_fast_slow condition's matched control (so the report pairs like with like)."""
    from core.analysis.directions import load_direction
    from core.experiments.sweep import load_sweep
    from core.paths import ASSETS

    d = load_direction("fast_slow")
    assert d.layers == list(range(29)) and d.method == "caa" and d.frames["source"] == "rollouts"
    assert d.meta["policy_sha256"] and d.contrast == ("quickly {t}", "slowly {t}")
    jobs = load_sweep(ASSETS / "sweeps" / "direction_speed.yaml")
    assert len(jobs) == 290  # 230 measured, 60 of the residual-covariance null (random_dir_resid) to run
    steer = {j.alpha: j.spec for j in jobs if j.condition == "dir_fast_slow"}
    for j in (j for j in jobs if j.condition == "random_dir"):
        assert j.spec == matched_control(steer[j.alpha], j.draw)
    for j in (j for j in jobs if j.condition == "random_dir_resid"):  # the same draw, the residual's covariance
        assert j.spec == matched_control(steer[j.alpha], j.draw).replace("]", ",cov=resid]")
    for name in ("target_fast", "target_slow", "target_up", "target_down"):
        target = next(j.spec for j in jobs if j.condition == name)
        assert {j.spec for j in jobs if j.condition == f"{name}_random"} == {matched_control(target, k) for k in range(10)}
