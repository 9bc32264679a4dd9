import pytest

from core.analysis import concepts as C
from core.analysis.vocab import project_all


REQUIRED = ["fast", "slow", "high", "low", "up", "down", "open", "close", "grip", "careful", "safe", "risk"]


def test_keywords_file_has_the_concepts():
    kw = C.load_keywords()
    assert set(REQUIRED) <= set(kw)
    assert {"fast", "faster", "fastest", "quick", "quickly", "swift"} <= set(kw["fast"])
    assert all(w == w.strip().lower() for ws in kw.values() for w in ws)


def test_planted_fast_vector_ranks_first(real_weights, tmp_path, plant):
    w = plant(real_weights, [[" fast", " quick", " quickly", " faster"], [" slow", " slowly", " slower", " gradually"]])
    proj = project_all(w, k=50, root=tmp_path, progress=False)
    hits = C.search(proj, "fast", top=3)
    assert hits[0].neuron == C.NeuronRef(0, 0)
    assert {"fast", "quick", "quickly", "faster"} <= set(hits[0].words)
    # the documented score: sum over distinct keyword words of 1 / (1 + first rank / 10)
    ranks = {}
    for r, t in enumerate(hits[0].tokens):
        ranks.setdefault(C.normalize(t), r)
    expected = sum(1 / (1 + ranks[x] / 10) for x in hits[0].words)
    assert hits[0].score == pytest.approx(expected)
    assert C.search(proj, "slow", top=1)[0].neuron == C.NeuronRef(0, 1)
    assert C.cluster(proj, "fast", k=1, layers=(0, 0)) == [C.NeuronRef(0, 0)]


def test_real_fast_neurons(real_proj):
    hits = C.search(real_proj, "fast", top=30)
    ids = {str(h.neuron) for h in hits}
    assert "L25:1187-" in ids  # FACTS.md: fast L25:1187(-), L27:188(-), L24:108(-); one spelling: L25:1187-
    assert all(h.score > 0 and h.words for h in hits)
    assert [h.score for h in hits] == sorted((h.score for h in hits), reverse=True)
    cl = C.cluster(real_proj, "fast", k=5, layers=(21, 26))
    assert len(cl) == 5 and all(21 <= n.layer <= 26 for n in cl)
    assert len({(n.layer, n.index) for n in cl}) == 5


def test_unknown_concept_lists_known(real_proj):
    with pytest.raises(ValueError, match=r"unknown concept 'zoom'.*fast.*slow"):
        C.search(real_proj, "zoom")


@pytest.mark.parametrize("text", ["26-21", "0-30", "a-b", "1-2-3", "-1"])
def test_bad_layer_range(text):
    with pytest.raises(ValueError, match="layer range"):
        C.parse_layer_range(text, 30)


def test_layer_range_parse():
    assert C.parse_layer_range("21-26", 30) == (21, 26)
    assert C.parse_layer_range("7", 30) == (7, 7)
    assert C.parse_layer_range(None, 30) == (0, 29)
    assert C.parse_layer_range((3, 4), 30) == (3, 4)


def test_matched_random_properties():
    cl = [C.NeuronRef(26, 5), C.NeuronRef(23, 1, sign=-1), C.NeuronRef(26, 9, sign=-1), C.NeuronRef(21, 0)]
    draws = C.matched_random(cl, d_mlp=12, seed=3, draws=50, n_layers=30)
    assert len(draws) == 50
    own = {(n.layer, n.index) for n in cl}
    for d in draws:
        assert sorted(n.layer for n in d) == sorted(n.layer for n in cl)  # same count per layer
        assert not own & {(n.layer, n.index) for n in d}
        assert len({(n.layer, n.index) for n in d}) == len(cl)
        assert all(0 <= n.index < 12 for n in d)
    assert len({tuple(d) for d in draws}) > 25  # independent draws differ
    assert C.matched_random(cl, 12, seed=3, draws=5, n_layers=30) == draws[:5]  # seeded, prefix-stable
    assert C.matched_random(cl, 12, seed=4, draws=5) != draws[:5]


def test_matched_random_errors():
    with pytest.raises(ValueError, match="draws 0"):
        C.matched_random([C.NeuronRef(1, 1)], 10, draws=0)
    with pytest.raises(IndexError, match="neuron L1:10"):
        C.matched_random([C.NeuronRef(1, 10)], 10)
    with pytest.raises(IndexError, match="layer 30"):
        C.matched_random([C.NeuronRef(30, 1)], 10, n_layers=30)
    with pytest.raises(ValueError, match="cannot draw"):
        C.matched_random([C.NeuronRef(1, 0), C.NeuronRef(1, 1)], 3)
