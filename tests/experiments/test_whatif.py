"""What-if preview: steered vs unsteered chunk at one observation, same noise, as eef paths."""

import numpy as np

from core.experiments.whatif import eef_path, preview


def test_path_integrates_clipped_osc_deltas():
    a = np.zeros((3, 7))
    a[0, 0], a[1, 2], a[2, 1] = 1.0, -0.5, 4.0  # the last one is clipped to 1
    p = eef_path(a, [0.1, 0.2, 0.3])
    assert p.shape == (4, 3)
    np.testing.assert_allclose(p[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(p[-1], [0.15, 0.25, 0.275])


def test_same_noise_gives_identical_chunks_without_a_steer_and_different_with_one(tiny_model):
    obs = tiny_model.example_observation(seed=1)
    eef = [0.0, 0.1, 1.0]
    same = preview(tiny_model, obs, eef, "none", noise_seed=3)
    np.testing.assert_array_equal(same.steered, same.base)
    assert same.divergence() == 0.0 and same.steered_path.shape == (tiny_model.info.chunk_size + 1, 3)
    again = preview(tiny_model, obs, eef, "clamp:L1:3@50", noise_seed=3)
    np.testing.assert_array_equal(again.base, same.base)  # the unsteered chunk does not depend on the spec
    assert np.abs(again.steered - again.base).max() > 1e-4
    assert again.spec == "clamp:L1:3@50" and again.steered_gripper.shape == (tiny_model.info.chunk_size,)
    reused = preview(tiny_model, obs, eef, "clamp:L1:3@50", noise_seed=3, base=same.base)
    np.testing.assert_array_equal(reused.steered, again.steered)
    other = preview(tiny_model, obs, eef, "none", noise_seed=4)
    assert np.abs(other.base - same.base).max() > 0  # the noise seed matters
    # The steer's hooks are gone after the call: a plain chunk with the same noise is the base one.
    from core.models.hooks import chunk_noise

    plain = tiny_model.predict_chunk(obs, noise=chunk_noise(tiny_model, 3))
    np.testing.assert_array_equal(plain, same.base)


def test_cli_whatif_prints_both_paths(tiny_smolvla_dir, capsys):
    """`vlalens whatif`: the dashboard's preview from the command line, at a LIBERO init state and after
    two unsteered steps (its own model load and env)."""
    import json

    from core.cli import main

    assert main(["whatif", "--model", str(tiny_smolvla_dir), "--steer", "clamp:L1:3@50", "--init", "1", "--at", "2",
                 "--control-draws", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["spec"] == "clamp:L1:3@50" and out["at"] == 2 and out["divergence_m"] > 0
    assert [c["spec"] for c in out["controls"]] == ["random:L1@50#0", "random:L1@50#1"]
    assert all(c["divergence_m"] > 0 and set(c) >= {"speed", "end"} for c in out["controls"])  # a clamp at 50 moves
    assert set(out["base"]) == set(out["steered"]) == {"speed", "end", "path_m", "gripper_mean"}
    assert out["base"] != out["steered"]
    assert main(["whatif", "--steer", "none", "--at", "-1"]) == 2  # bad input: one line, before any load
    assert "--at=-1 is invalid" in capsys.readouterr().err
    assert main(["whatif", "--steer", 'prompt:"go "', "--control-draws", "1"]) == 2
    assert "has no matched random control" in capsys.readouterr().err


def test_matched_random_control_paths(tiny_model):
    """control_draws: the matched random control's chunks under the same noise, one per draw, each a
    different random neuron in the steered neuron's layer; the unsteered and steered chunks unchanged."""
    from core.steering.spec import resolve_spec

    obs = tiny_model.example_observation(seed=1)
    eef = [0.0, 0.1, 1.0]
    plain = preview(tiny_model, obs, eef, "clamp:L1:3-@50", noise_seed=3)
    res = preview(tiny_model, obs, eef, "clamp:L1:3-@50", noise_seed=3, control_draws=2)
    np.testing.assert_array_equal(res.steered, plain.steered)
    np.testing.assert_array_equal(res.base, plain.base)
    assert res.control_specs == ["random:L1-@50#0", "random:L1-@50#1"]
    assert len(res.controls) == len(res.control_paths) == len(res.control_divergences()) == 2
    drawn = [resolve_spec(tiny_model, c) for c in res.control_specs]
    assert drawn[0] != drawn[1] and all(d.startswith("clamp:L1:") and d.endswith("-@50") for d in drawn)
    assert all(np.abs(c - res.base).max() > 0 for c in res.controls)  # a random clamp at 50 moves it too
    import pytest

    with pytest.raises(ValueError, match="no matched random control"):
        preview(tiny_model, obs, eef, 'prompt:"go "', control_draws=1)
    with pytest.raises(ValueError, match="control_draws=-1 is invalid"):
        preview(tiny_model, obs, eef, "clamp:L1:3@5", control_draws=-1)
