"""The spec side of sweep files: every shipped sweep loads, paired draws spread a random control over
the episodes, and bad pair_draws values fail with one line naming them."""

from __future__ import annotations

from collections import Counter

import pytest

from core.experiments.sweep import SweepError, load_sweep
from core.paths import ASSETS
from core.steering.spec import parse_spec

SWEEPS = sorted((ASSETS / "sweeps").glob("*.yaml"))


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_shipped_sweeps_load(path):
    jobs = load_sweep(path)
    assert jobs and len({j.rollout_id for j in jobs}) == len(jobs)


def test_speed_study_cells():
    jobs = load_sweep(ASSETS / "sweeps" / "embedded_speed_study.yaml")
    assert {(j.suite, j.task, j.horizon) for j in jobs} == {("libero_object", 0, 400)}
    cells = Counter(j.condition for j in jobs)
    assert cells == {"baseline": 10, "prompt_quickly": 10, "prompt_slowly": 10, "keyword_fast": 30,
                     "attributed_fast": 30, "sae_fast_slow": 20, "random_fast": 30, "random_attributed": 20,
                     "random_vector": 20}
    assert {j.spec for j in jobs if j.condition == "prompt_quickly"} == {'prompt:"quickly "'}
    assert {j.alpha for j in jobs if j.condition == "keyword_fast"} == {-10, 5, 10}
    # Paired: at each alpha, init i runs draw i, so the 10 inits see 10 different random clusters.
    for cond, alphas in (("random_fast", (-10, 5, 10)), ("random_attributed", (-10, 10)), ("random_vector", (-8, 8))):
        rand = [j for j in jobs if j.condition == cond]
        for alpha in alphas:
            assert sorted((j.init, j.draw) for j in rand if j.alpha == alpha) == [(i, i) for i in range(10)]
    assert {j.spec for j in jobs if j.condition == "random_fast" and j.alpha == 5 and j.draw == 3} == {"random:~fast/3@5#3"}
    assert {j.spec for j in jobs if j.condition == "keyword_fast"} == {f"concept:fast/3@{a}" for a in (-10, 5, 10)}
    # The attributed cluster keeps each neuron's sign (the direction that raised speed in `vlalens attribute`),
    # and its control draws one neuron in each of its layers with the same sign.
    assert {j.spec for j in jobs if j.condition == "attributed_fast" and j.alpha == -10} == {"clamp:L1:801,L0:1366-,L2:1053-@-10"}
    assert {j.spec for j in jobs if j.condition == "random_attributed" and j.draw == 0 and j.alpha == 10} == {"random:L1,L0-,L2-@10#0"}


def test_seed_b_clusters_are_signed():
    jobs = load_sweep(ASSETS / "sweeps" / "seed_b_cluster.yaml")
    fast = {j.spec for j in jobs if j.condition == "fast_cluster"}
    assert fast and all(s.startswith("clamp:L25:1187-,L27:188-") for s in fast)
    lean = {j.spec for j in load_sweep(ASSETS / "sweeps" / "seed_b_lean.yaml") if j.condition == "fast_L25_1187"}
    assert lean == {"clamp:L25:1187-@10"}


BASE = """\
tasks: [{suite: libero_object, task: 0, inits: 4}]
seeds: [0, 1]
alphas: [5, -5]
conditions:
  - {name: baseline}
"""


def _load(tmp_path, cond: str):
    p = tmp_path / "s.yaml"
    p.write_text(BASE + f"  - {cond}\n")
    return load_sweep(p)


def test_pair_draws_spread_over_episodes(tmp_path):
    jobs = [j for j in _load(tmp_path, "{name: r, spec: 'random:L1-,L2@5#0', draws: 3, pair_draws: true}")
            if j.condition == "r"]
    # 8 episodes (4 inits x 2 seeds, in init-then-seed order): episode e runs draw e mod 3, at each alpha.
    assert len(jobs) == 2 * 8
    assert [(j.init, j.seed, j.draw) for j in jobs if j.alpha == 5] == \
        [(0, 0, 0), (0, 1, 1), (1, 0, 2), (1, 1, 0), (2, 0, 1), (2, 1, 2), (3, 0, 0), (3, 1, 1)]
    assert {j.spec for j in jobs if j.draw == 2 and j.alpha == -5} == {"random:L1-,L2@-5#2"}
    unpaired = [j for j in _load(tmp_path, "{name: r, spec: 'random:L1@5#0', draws: 3}") if j.condition == "r"]
    assert len(unpaired) == 2 * 8 * 3


@pytest.mark.parametrize("cond, message", [
    ("{name: r, spec: 'random:L1@5#0', draws: 9, pair_draws: true}",
     "conditions[1].draws: 9 is invalid with pair_draws: expected at most 8"),
    ("{name: r, spec: 'random:L1@5#0', pair_draws: true}", "conditions[1].pair_draws: needs draws: N"),
    ("{name: r, spec: 'random:L1@5#0', draws: 2, pair_draws: 'yes'}",
     "conditions[1].pair_draws: 'yes' is invalid: expected true or false"),
    ("{name: r, spec: 'concept:fast/3@5', draws: 2, pair_draws: true}",
     "only a condition with a random:… or random-vector:… steer can have draws"),
    ("{name: r, spec: 'concept:quick/3@5'}", "concept 'quick'"),
])
def test_bad_pair_draws_name_the_value(tmp_path, cond, message):
    with pytest.raises(SweepError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        _load(tmp_path, cond)
    assert "\n" not in str(e.value)


def test_ranges_are_inclusive_everywhere():
    (r,) = parse_spec("random:5/L21-26@5#0")
    (n,) = parse_spec("clamp:L1:1@1[steps=0-20]")
    assert r.layer_range == (21, 26) and n.window.steps == (0, 20)
    assert n.window.active(20) and not n.window.active(21)


def test_a_list_of_controls_keeps_the_matched_one_in_the_rows(tmp_path):
    """`control: [a, b]`: the rows name the first (the report's "d vs random"); the others only add report
    tables, so the rollouts and their ids are the same as with `control: a` alone."""
    p = tmp_path / "s.yaml"
    cells = "  - {name: a, spec: 'random:L1@5#0', draws: 2}\n  - {name: b, spec: 'random:L2@5#0', draws: 2}\n"
    p.write_text(BASE + "  - {name: s, spec: 'clamp:L1:3@5', control: [a, b]}\n" + cells)
    both = load_sweep(p)
    p.write_text(BASE + "  - {name: s, spec: 'clamp:L1:3@5', control: a}\n" + cells)
    assert [(j.rollout_id, j.control) for j in both] == [(j.rollout_id, j.control) for j in load_sweep(p)]
    assert {j.control for j in both if j.condition == "s"} == {"a"}
    for bad, message in [("[a, nope]", "conditions[1].control: 'nope' names no other condition"),
                         ("[a, a]", "conditions[1].control: ['a', 'a'] is invalid: expected a condition name or a "
                                    "list of distinct names"),
                         ("[]", "conditions[1].control: [] is invalid"), ("[s]", "'s' names no other condition")]:
        p.write_text(BASE + f"  - {{name: s, spec: 'clamp:L1:3@5', control: {bad}}}\n" + cells)
        with pytest.raises(SweepError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
            load_sweep(p)
        assert "\n" not in str(e.value)


def test_objects_fill_the_instruction_template(tmp_path):
    f = tmp_path / "objects.yaml"
    f.write_text("tasks: [{suite: libero_object, task: 0, inits: 2, objects: [milk, tomato_sauce],\n"
                 "         instruction: 'quickly pick up the {object} and place it in the basket'}]\n"
                 "conditions:\n  - {name: baseline}\n"
                 "  - {name: told_butter, instruction: 'pick up the butter and place it in the basket'}\n")
    jobs = load_sweep(f)
    base = Counter(j.instruction for j in jobs if j.condition == "baseline")
    assert base == {"quickly pick up the milk and place it in the basket": 2,
                    "quickly pick up the tomato sauce and place it in the basket": 2}
    assert {j.instruction for j in jobs if j.condition == "told_butter"} == {"pick up the butter and place it in the basket"}
    assert len({j.rollout_id for j in jobs}) == len(jobs) == 6  # told_butter: once per init, not per object
    f.write_text("tasks: [{suite: libero_object, task: 0, inits: 1, objects: [butter]}]\nconditions:\n  - {name: b}\n")
    assert [j.instruction for j in load_sweep(f)] == ["pick up the butter and place it in the basket"]


@pytest.mark.parametrize("task, cond, match", [
    ("objects: [marmalade]", "", r"objects: 'marmalade' is invalid: expected one of alphabet soup, bbq sauce"),
    ("objects: [milk, milk]", "", r"objects: \['milk', 'milk'\] is invalid: expected a non-empty list of distinct"),
    ("objects: [milk], instruction: 'pick up the milk'", "", r"instruction: 'pick up the milk' is invalid with objects"),
    ("instruction: 'pick up the {object}'", "", r"has \{object\} but the task lists no objects"),
    ("inits: 1", ", instruction: 'take the {object}'", r"conditions\[0\].instruction: .* has \{object\}, but a task"),
    ("inits: 1", ", instruction: ''", r"conditions\[0\].instruction: '' is invalid: expected a non-empty string"),
])
def test_bad_objects_and_instructions_fail_with_one_line(tmp_path, task, cond, match):
    f = tmp_path / "bad.yaml"
    f.write_text(f"tasks: [{{suite: libero_object, task: 0, {task}}}]\nconditions:\n  - {{name: c{cond}}}\n")
    with pytest.raises(SweepError, match=match):
        load_sweep(f)
