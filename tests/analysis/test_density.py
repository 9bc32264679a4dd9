import numpy as np
import pytest
import torch

from core.analysis import density as D
from core.analysis.concepts import load_keywords
from core.analysis.vocab import project_matrix, token_strings


THEMES = [[" fast", " faster", " fastest", " quick", " quickly", " rapid"],
          [" dog", " dogs", " cat", " cats", " puppy", " pet"],
          [" red", " blue", " green", " yellow", " purple", " orange"]]


@pytest.fixture(scope="module")
def table(real_weights):
    return D.WordTable(token_strings(real_weights), load_keywords())


def ids_of(real_weights, words, fill=30):
    """A top-30 id list: the given one-token words, then neutral filler tokens."""
    tok = real_weights.tokenizer
    one = lambda w: tok.encode(w, add_special_tokens=False)[0]  # noqa: E731
    ids = [one(w) for w in words]
    filler = [one(w) for w in [" the", " of", ",", ".", " and", "1", " in", " is"]]
    return np.array([ids + (filler * 5)[: fill - len(ids)]])


def test_lexical_definition(real_weights, table):
    stem = ids_of(real_weights, [" fast", " faster", " fastest", " fasting"])
    dupes = ids_of(real_weights, [" fast", "fast", " Fast", "Fast", " faster", " fastest"])  # 3 distinct
    kwset = ids_of(real_weights, [" quick", " swift", " rapid", " fast"])  # keyword set 'fast'
    none = ids_of(real_weights, [" table", " river", " music", " glass"])
    got = [bool(D.lexical(table, table.distinct_words(x))[0]) for x in (stem, dupes, kwset, none)]
    assert got == [True, False, True, False]


def test_embedding_definition(real_weights, table):
    # (" swift" would not do: MiniLM puts it nearer the singer and the language, cos 0.26 to fast)
    lists = [ids_of(real_weights, [" quick", " fast", " rapid", " quickly"]),
             ids_of(real_weights, [" table", " river", " music", " glass"])]
    words = [table.distinct_words(x) for x in lists]
    used = np.unique(np.concatenate(words))
    used = used[used >= 0]
    emb = np.zeros((len(table.words), 384), np.float32)
    emb[used] = D.embed_words([table.words[i] for i in used])
    assert [bool(D.embedding(w, emb)[0]) for w in words] == [True, False]


def test_minilm_matches_facts():
    e = D.embed_words(["fast", "quick", "table"])
    assert float(e[0] @ e[1]) == pytest.approx(0.65, abs=0.02)
    assert float(e[0] @ e[2]) == pytest.approx(0.29, abs=0.02)


def test_null_low_and_planted_high(real_weights, table, plant):
    """Random directions with a real value-vector layer's mean/covariance score low; vectors planted
    as sums of coherent tokens' unembedding rows score high on both measures."""
    w = plant(real_weights, THEMES, n_random=0)
    null = D.null_vectors(real_weights.down_proj[10], 48, torch.Generator().manual_seed(0))
    x = project_matrix(real_weights, [torch.cat([w.down_proj[0], null], 1)], k=30, progress=False)
    words = table.distinct_words(x["pos_ids"][0])
    used = np.unique(words)
    used = used[used >= 0]
    emb = np.zeros((len(table.words), 384), np.float32)
    emb[used] = D.embed_words([table.words[i] for i in used])
    lex, em = D.lexical(table, words), D.embedding(words, emb)
    assert lex[:1].all() and em[:3].all()  # the colour/pet themes share no stem; all are embedding-coherent
    assert lex[3:].mean() < 0.1 and em[3:].mean() < 0.1


def test_null_vectors_match_moments(real_weights):
    w = real_weights.down_proj[20].float()
    n = 20000
    x = D.null_vectors(w, n, torch.Generator().manual_seed(0))
    # Each of the 576 means within 5 standard errors (measured max 3.9; zero-mean nulls would be 11.3 off).
    z = (x.mean(1) - w.mean(1)) / (w.std(1) / n ** 0.5)
    assert float(z.abs().max()) < 5
    c_w, c_x = torch.cov(w), torch.cov(x)
    # Sampling error ~ sqrt(576 / 20000) = 0.17 (measured 0.13); nulls with only the variances would be 0.6 off.
    assert float((c_x - c_w).norm() / c_w.norm()) < 0.25


def test_density_rows_on_planted(real_weights, tmp_path, plant):
    w = plant(real_weights, THEMES * 2, n_random=6)
    rows = D.semantic_density(w, n_null=12, progress=False, root=tmp_path)
    assert len(rows) == 1 and set(rows[0]) == {"layer", "lexical", "embedding", "lexical_null", "embedding_null"}
    assert rows[0]["embedding"] >= 0.5  # 12 of 18 planted (the null, drawn from this theme-made
    assert all(0 <= v <= 1 for v in rows[0].values())  # layer's own covariance, is no control here)
    assert (tmp_path / "density").is_dir() and D.semantic_density(w, n_null=12, root=tmp_path) == rows
    with pytest.raises(ValueError, match="null size 1"):
        D.semantic_density(w, n_null=1, root=tmp_path)


@pytest.mark.slow
def test_real_density_profile(real_weights):
    rows = D.semantic_density(real_weights, progress=False)
    early = np.mean([r["lexical"] for r in rows[:18]])
    late = np.mean([r["lexical"] for r in rows[20:]])
    assert late > 2 * early
