"""`vlalens figures` draws the results pages' images from the claims and from a real results dir, and a
plot appears only where it has something to show (also in `vlalens report`)."""

from __future__ import annotations

from core.experiments.figures import build_figures, summary_from_claims
from core.experiments.reproduce import load_claims
from core.experiments.store import ResultStore


def _store(root, steered: bool):
    """A results dir like a sweep's: 6 baseline rollouts and 6 of a prompt, plus (steered) 6 at each α of
    an SAE vector; open/closed counts spread so the intervals have width."""
    store = ResultStore(root)
    conds = [("baseline", "none", None), ("prompt_quickly", 'prompt:"quickly "', None)]
    if steered:
        conds += [("sae_open_close", f"sae:L16:v=open_close@{a}", float(a)) for a in (-8, 8, 16)]
    for cond, spec, alpha in conds:
        for i in range(6):
            o = 80 + 5 * i + (0 if alpha is None else int(alpha) * 3)
            store.write(dict(rollout_id=f"{cond}{alpha}{i}", model="embedded", suite="libero_object", task=0, init=i,
                             seed=0, instruction="pick it up", spec=spec, alpha=alpha, condition=cond, steps=160,
                             success=i % 2 == 0, open_steps=o, closed_steps=160 - o,
                             mean_disp=0.005 + 0.0003 * i + (0.002 if cond == "prompt_quickly" else 0),
                             max_height=0.28))
    store.compact()
    return root


def test_claims_rebuild_the_committed_figures(tmp_path):
    paths = {p.name: p for p in build_figures(out=tmp_path)}
    assert {"fig3_open_ratio.png", "fig3_lite_vs_controls.png", "speed_study_effects.png",
            "speed_study_speed_vs_alpha.png"} <= set(paths)
    # The speed study measures speed: no gripper-ratio panel for it; the gripper tables draw no speed effects.
    assert "speed_study_vs_controls.png" not in paths and "fig3_effects.png" not in paths
    assert {"dashboard.jpg", "dashboard_annotated.jpg"} <= set(paths)  # from assets/screenshots/dashboard.png
    for p in paths.values():
        magic = b"\x89PNG\r\n\x1a\n" if p.suffix == ".png" else b"\xff\xd8\xff"
        assert p.read_bytes().startswith(magic) and 5_000 < p.stat().st_size <= 200 * 1024, p


def test_claims_summary_holds_the_measured_intervals():
    s = summary_from_claims(load_claims()["fig3_lite"])
    row = s[(s["condition"] == "sae_open_close") & (s["alpha"] == 16)].iloc[0]
    assert (row.open_ratio, row.open_ratio_lo, row.open_ratio_hi) == (2.80, 1.88, 4.86)
    assert (row.ratio_vs_rand, row.control) == (3.38, "random_vector")


def test_results_dir_without_alpha_has_no_ratio_curve(tmp_path):
    from core.experiments.report import build_report

    flat = _store(tmp_path / "flat", steered=False)
    names = {p.name for p in build_figures([str(flat)], out=tmp_path / "img")}
    assert names == {"flat_effects.png"}  # the prompt's speed effect, and no empty Fig. 3
    html = build_report(flat, n_boot=100)["html"]
    text = open(html, encoding="utf-8").read()
    assert "seed A, Fig. 3" not in text and "Speed effect vs success" in text

    steered = _store(tmp_path / "steered", steered=True)
    names = {p.name for p in build_figures([str(steered)], out=tmp_path / "img2")}
    assert names == {"steered_open_ratio.png", "steered_effects.png"}
    text = open(build_report(steered, n_boot=100)["html"], encoding="utf-8").read()
    assert "seed A, Fig. 3" in text


def test_bad_source_is_one_clear_error(tmp_path, capsys):
    from core.cli import main

    assert main(["figures", str(tmp_path / "nope"), "--out", str(tmp_path / "img")]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "no such results dir or JSON file" in err and not (tmp_path / "img").exists()


def test_density_and_attribution_json(tmp_path):
    import json

    dens = [dict(layer=l, lexical=0.01 * l, embedding=0.02 * l, lexical_null=0.005, embedding_null=0.03)
            for l in range(4)]
    rows = [dict(kind="neuron", layer=l, neuron=i, sign=1, score=0.1, attribution=(-1) ** i * 0.01 * (4 - l),
                 grad=0.1, act_diff=0.1, sign_agree=1.0, ref=f"L{l}:{i}") for l in range(4) for i in range(3)]
    rows.append(dict(kind="sae", layer=2, feature=5, sign=1, score=9.0, attribution=9.0, grad=1.0, act_diff=1.0,
                     sign_agree=1.0, ref="sae:L2:F5"))  # SAE rows are not neurons of a layer
    check = dict(n_neurons=2, n_frames=1, pearson=0.9, spearman=0.8,
                 rows=[dict(layer=0, neuron=0, top=True, estimate=0.1, actual=0.12),
                       dict(layer=1, neuron=1, top=False, estimate=-0.01, actual=0.0)])
    (tmp_path / "d.json").write_text(json.dumps(dens))
    (tmp_path / "a.json").write_text(json.dumps(dict(meta=dict(metric="speed", n_frames=1, contrast="x"), rows=rows,
                                                     check=check)))
    paths = build_figures([str(tmp_path / "d.json"), str(tmp_path / "a.json")], out=tmp_path / "img",
                          data_out=tmp_path / "data")
    assert sorted(p.name for p in paths) == ["attribution_speed.png", "density.png"]
    compact = json.loads((tmp_path / "data" / "attribution_speed.json").read_text())
    assert [r["abs_attribution"] for r in compact["layers"]] == [0.12, 0.09, 0.06, 0.03]
    # The compact copy draws the same figure on its own (what a fresh clone has).
    again = build_figures([str(tmp_path / "data" / "attribution_speed.json")], out=tmp_path / "img2")
    assert [p.name for p in again] == ["attribution_speed.png"]
