"""Every sweep results row says what it was computed with: SHA-256 of the policy weights, the SAE and the
steering vector, library versions, torch threads and CPU; the report warns when a dir mixes them."""

from importlib.metadata import version

import pandas as pd
import pytest
import torch

from exptest_helpers import cpu_model_name, sha256
from core.experiments.provenance import FIELDS, provenance
from core.experiments.report import provenance_summary
from core.experiments.store import ResultStore
from core.experiments.sweep import run_sweep

SWEEP = """\
name: provenance
horizon: 2
seeds: [0]
tasks:
  - {suite: libero_object, task: 0, inits: 1}
record_poses: false
conditions:
  - {name: baseline}
  - {name: sae, spec: "sae:L16:v=VECTOR@4[sae=SAE]"}
"""


@pytest.fixture(scope="module")
def rows(tmp_path_factory, own_sae_files, libero_assets):
    root = tmp_path_factory.mktemp("prov")
    (root / "s.yaml").write_text(SWEEP.replace("VECTOR", str(own_sae_files["vector"]))
                                 .replace("SAE", str(own_sae_files["sae"])))
    stats = run_sweep(root / "s.yaml", root / "out", workers=0, progress=False)
    assert stats["done"] == 2 and stats["failed"] == 0
    return ResultStore(root / "out").rollouts().set_index("condition")


def test_a_sweep_row_carries_hashes_and_versions(rows, own_sae_files, embedded_weights_file):
    """Expected digests: hashlib over the file LeRobot actually read the weights from, and over this test's
    own SAE and vector files (one weight moved, so the shipped files' hashes would not match)."""
    sae, base = rows.loc["sae"], rows.loc["baseline"]
    assert sae["policy_sha256"] == base["policy_sha256"] == sha256(embedded_weights_file)
    assert sae["sae_sha256"] == own_sae_files["sae_sha256"]
    assert sae["vector_sha256"] == own_sae_files["vector_sha256"]
    assert base["sae_sha256"] == "" and base["vector_sha256"] == ""  # unsteered: no SAE used
    for col, pkg in (("torch_version", "torch"), ("lerobot_version", "lerobot"), ("sae_lens_version", "sae-lens"),
                     ("mujoco_version", "mujoco")):
        assert sae[col] == version(pkg)
    assert sae["cpu_model"] == cpu_model_name()
    assert sae["torch_threads"] == str(torch.get_num_threads())  # an in-process run: this process's count


def test_report_warns_on_mixed_provenance(rows):
    df = rows.reset_index()
    line, warnings = provenance_summary(df)
    assert warnings == [] and df.loc[0, "policy_sha256"][:12] in line and "torch thread" in line
    # A second steered row computed with a rebuilt vector on another CPU.
    rebuilt = df[df["condition"] == "sae"].assign(rollout_id="other", vector_sha256="0" * 64, cpu_model="CPU B")
    _, warnings = provenance_summary(pd.concat([df, rebuilt], ignore_index=True))
    assert any("vector_sha256" in w and "000000000000" in w for w in warnings)
    assert any("cpu_model" in w and "CPU B" in w for w in warnings)
    assert not any("sae_sha256" in w for w in warnings)  # the baseline's empty SAE hash is no mix


def test_bad_spec_leaves_hashes_empty():
    p = provenance(None, "sae:L16:v=no_such_vector@4")
    assert set(p) == set(FIELDS) and p["vector_sha256"] == "" and p["policy_sha256"] == ""
