"""The metric -> contrast table (core.analysis.contrasts): one home for `vlalens attribute` and the
dashboard's effect list."""

from __future__ import annotations

import json

import pytest

from core.analysis.contrasts import CONTRASTS, DEFAULT_CONTRAST, contrast_for, contrast_prompts

TASK = "pick up the alphabet soup and place it in the basket"


def test_each_metric_reads_its_own_words():
    assert contrast_for("speed") == DEFAULT_CONTRAST == ("quickly {t}", "slowly {t}")
    assert contrast_for("vertical") == ("{t}, lifting it high", "{t}, keeping it low")  # the embedded task's words
    assert contrast_for("gripper") == ("open the gripper and {t}", "close the gripper and {t}")
    assert contrast_prompts("quickly " + TASK + ", keeping it low", contrast_for("vertical")) == \
        (TASK + ", lifting it high", TASK + ", keeping it low")
    with pytest.raises(ValueError, match="metric 'fast': expected one of gripper, speed, vertical or toward:OBJ"):
        contrast_for("fast")


def test_object_contrast_swaps_the_named_object():
    """toward:OBJ reads the instruction naming OBJ against the task's own; {t|OBJ} works in any template."""
    assert contrast_for("toward:cream_cheese") == ("{t|cream cheese}", "{t}")
    assert contrast_prompts("slowly " + TASK, contrast_for("toward:milk")) == (TASK.replace("alphabet soup", "milk"), TASK)
    assert contrast_prompts(TASK, ("quickly {t|butter}", "{t}"))[0] == "quickly pick up the butter and place it in the basket"


def test_the_first_pair_that_tokenises_evenly(tiny_model):
    tok = tiny_model.language_weights().tokenizer
    for metric, pairs in CONTRASTS.items():
        pair = contrast_for(metric, tiny_model)
        pos, neg = contrast_prompts(TASK, pair)
        assert len(tok(pos)["input_ids"]) == len(tok(neg)["input_ids"])
        assert pairs.index(pair) == next(i for i, p in enumerate(pairs) if len(set(
            len(tok(t)["input_ids"]) for t in contrast_prompts(TASK, p))) == 1)


def test_cli_and_dashboard_read_vertical_against_the_same_pair(tiny_smolvla_dir, tiny_model, capsys):
    from app.panels import effect
    from core.cli import main

    assert effect.CONTRASTS is CONTRASTS  # the dashboard's dropdown lists the same table
    code = main(["attribute", "--model", str(tiny_smolvla_dir), "--metric", "vertical", "--synthetic", "--frames",
                 "1", "--check", "0", "--top", "1", "--json"])
    assert code == 0
    assert json.loads(capsys.readouterr().out)["meta"]["contrast"] == list(contrast_for("vertical", tiny_model))
