"""`vlalens reproduce`: rerun the sweep and benchmark tables behind the README's findings and check each
claimed figure against the 95 % CI measured now (tables with `data:` are listed as recorded, not rerun).

The claims live in one file, assets/claims.yaml (the README quotes the same numbers), so the two
cannot drift silently. Per table:

    fig3:
      sweep: assets/sweeps/seed_a_gripper_quick.yaml   # what to run (resumable, into OUT/<table>)
      inits: 5                                         # optional: only the first N init states of each task
      metric: open_ratio                               # default metric of the cells
      cells:
        - {cell: "α=16", condition: sae_open_close, alpha: 16, claimed: 2.80, ci: [1.88, 4.86], n: 10}

Cell selectors: condition (default: the baseline), alpha (absent = no alpha), instruction (exact).
Metrics and their interval: `open_ratio` (pooled Σ open / Σ closed, bootstrap over rollouts),
`success` (Wilson), `within_target` (the share of a `target:` cell's rollouts whose mean speed lies within
±10 % of their target, the report's "within ±10 %"; Wilson), `mean:COL`, `ratio:COL`, `diff:COL` and
`d:COL` (mean of COL over the cell, over the cell divided by / minus the `over:` cell, Cohen's d against it
as `vlalens report` computes it; percentile bootstrap). `ci: [lo, hi]` and `n` record the interval the
claim was measured with (the figures command draws them when no results dir is at hand). A table without
cells prints every cell of its sweep for its metric, measured only (no claim yet). Benchmark cells run
`command` once and read one number with `pattern`; a one-run ratio has no CI, so it is checked against the
README's `target` (e.g. ">= 1.7").
A claim passes when it lies inside the measured interval (or meets its target). A cell marked
`missed: "why"` records a target the project has measured and not met: missing it again is reported as
a known miss, not a failure (`vlalens reproduce` exits 1 only for a claim the project says it meets).
A table with `data: FILE` instead of a sweep is recorded, not rerun: its figures come from one run of its
page's command (too long, or not a sweep), FILE is that run's committed JSON (tests/docs/test_claims.py
checks the cells against it), and `vlalens reproduce` lists its cells as recorded without checking them.
"""

from __future__ import annotations

import math
import operator
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from core.paths import ASSETS, REPO

CLAIMS = ASSETS / "claims.yaml"
CELL_KEYS = {"cell", "condition", "alpha", "instruction", "over", "metric", "claimed", "target", "command", "pattern",
             "note", "ci", "n", "missed"}
# controls: {condition: its matched random control condition} (drawn side by side by `vlalens figures`).
# data: the committed JSON of a table measured once by its page's command and not rerun (no sweep).
TABLE_KEYS = {"title", "readme", "sweep", "inits", "horizon", "metric", "cells", "note", "controls", "data"}
_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


@dataclass
class Check:
    table: str
    cell: str
    claimed: float | None
    measured: float
    lo: float
    hi: float
    n: int
    ok: bool | None  # None: nothing claimed (measured only)
    how: str = ""  # the interval's kind, or the target checked
    missed: str = ""  # claims.yaml records this target as not met (why); missing it again is no failure

    @property
    def failed(self) -> bool:
        """A claim the project says it meets, not met now (what makes `vlalens reproduce` exit 1)."""
        return self.ok is False and not self.missed

    def line(self) -> str:
        claimed = "—" if self.claimed is None else _num(self.claimed)
        ci = "" if math.isnan(self.lo) else f" [{_num(self.lo)}, {_num(self.hi)}]"
        verdict = {True: "ok", False: "OUTSIDE", None: "measured only"}[self.ok]
        if self.missed:
            verdict = "missed (known)" if self.ok is False else f"{verdict} (recorded as missed)"
        return f"{self.cell:<34} {claimed:>10}  {_num(self.measured) + ci:<30} {self.n:>4}  {verdict} {self.how}"


def _num(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if math.isinf(x):
        return "inf"
    a = abs(x)
    return f"{x:.0f}" if a >= 100 else f"{x:.3g}" if a >= 1 else f"{x:.3f}" if a >= 0.01 else f"{x:.2e}"


def load_claims(path: str | Path = CLAIMS) -> dict:
    """The claims file, checked key by key (a typo must not silently drop a claim)."""
    import yaml

    path = Path(path)
    cfg = yaml.safe_load(path.read_text()) or {}
    tables = cfg.get("tables")
    if not isinstance(tables, dict) or not tables:
        raise ValueError(f"{path}: expected a 'tables:' mapping of table name -> {{sweep, cells}}")
    for name, t in tables.items():
        bad = sorted(set(t) - TABLE_KEYS)
        if bad:
            raise ValueError(f"{path}: table {name!r}: unknown key {bad[0]!r} (allowed: {', '.join(sorted(TABLE_KEYS))})")
        if "data" in t and ("sweep" in t or not isinstance(t["data"], str)):
            raise ValueError(f"{path}: table {name!r}: 'data' is the JSON file of a table that is not rerun: "
                             "expected one path and no 'sweep'")
        for i, c in enumerate(t.get("cells") or []):
            bad = sorted(set(c) - CELL_KEYS)
            if bad:
                raise ValueError(f"{path}: {name}.cells[{i}]: unknown key {bad[0]!r} "
                                 f"(allowed: {', '.join(sorted(CELL_KEYS))})")
            if "target" in c and not re.fullmatch(r"(>=|<=|>|<)\s*-?[0-9.]+", str(c["target"])):
                raise ValueError(f"{path}: {name}.cells[{i}].target: {c['target']!r} is invalid: expected e.g. '>= 1.7'")
            ci = c.get("ci")
            if ci is not None and not (isinstance(ci, list) and len(ci) == 2 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in ci) and ci[0] <= ci[1]):
                raise ValueError(f"{path}: {name}.cells[{i}].ci: {ci!r} is invalid: expected [lo, hi] with lo <= hi")
    return tables


# ----- measuring a cell from a results table ---------------------------------------------------------

def _select(df, cell: dict, prefix: str = ""):
    import pandas as pd

    cond = cell.get(prefix + "condition")
    if cond is None:
        names = df.loc[df["spec"] == "none", "condition"].unique().tolist()
        cond = "baseline" if "baseline" in names else (names[0] if names else None)
    sel = df[(df["condition"] == cond) & df["error"].isna()]
    alpha = cell.get(prefix + "alpha")
    sel = sel[sel["alpha"].isna()] if alpha is None else sel[(sel["alpha"] - float(alpha)).abs() < 1e-9]
    instr = cell.get(prefix + "instruction")
    if instr is not None:
        sel = sel[sel["instruction"] == instr]
    return sel if isinstance(sel, pd.DataFrame) else sel.to_frame()


def measure(df, cell: dict, metric: str, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float, int, str]:
    """(value, lo, hi, n, interval kind) of one cell of a results table."""
    import numpy as np

    from core.experiments.stats import bootstrap_ci, ratio_with_ci, wilson

    a = _select(df, cell)
    n = len(a)
    if metric == "open_ratio" and isinstance(cell.get("over"), dict):  # ÷ the reference's ratio, as the report's
        from core.experiments.stats import ratio_of_ratios_with_ci

        b = _select(df, {k: cell["over"].get(k) for k in ("condition", "alpha", "instruction")})
        v, lo, hi = ratio_of_ratios_with_ci(a["open_steps"], a["closed_steps"], b["open_steps"], b["closed_steps"],
                                            n_boot=n_boot, seed=seed)
        return v, lo, hi, min(n, len(b)), "bootstrap 95 %"
    if metric == "open_ratio":
        v, lo, hi = ratio_with_ci(a["open_steps"], a["closed_steps"], n_boot=n_boot, seed=seed)
        return v, lo, hi, n, "bootstrap 95 %"
    if metric == "success":
        k = int(a["success"].sum())
        lo, hi = wilson(k, n)
        return (k / n if n else math.nan), lo, hi, n, "Wilson 95 %"
    if metric == "within_target":  # exactly the report's "within ±10 %" of a target: cell
        from core.experiments.report import _tracking

        tr = _tracking(a)
        m = int(a["target_speed"].notna().sum()) if tr else 0
        k = tr.get("within_10pct", 0)
        lo, hi = wilson(k, m)
        return (k / m if m else math.nan), lo, hi, m, "Wilson 95 %"
    kind, _, col = metric.partition(":")
    if kind not in ("mean", "ratio", "diff", "d") or not col:
        raise ValueError(f"metric {metric!r} is invalid: expected open_ratio, success, within_target, mean:COL, "
                         "ratio:COL, diff:COL or d:COL")
    x = a[col].to_numpy(dtype=float)
    if kind == "mean":
        lo, hi = bootstrap_ci(np.mean, [x], n_boot=n_boot, seed=seed)
        return (float(np.mean(x)) if n else math.nan), lo, hi, n, "bootstrap 95 %"
    over = cell.get("over")
    if not isinstance(over, dict):
        raise ValueError(f"cell {cell.get('cell')!r}: metric {metric} needs 'over:' (the cell it is compared with)")
    b = _select(df, {k: over.get(k) for k in ("condition", "alpha", "instruction")}).loc[:, col].to_numpy(dtype=float)
    if kind == "d":  # exactly vlalens report's d vs its reference (same resamples, same seed)
        from core.experiments.stats import d_with_ci

        v, lo, hi = d_with_ci(x, b, n_boot=n_boot, seed=seed) if len(x) and len(b) else (math.nan,) * 3
        return v, lo, hi, min(n, len(b)), "bootstrap 95 %"
    f = (lambda p, q: np.mean(p) / np.mean(q)) if kind == "ratio" else (lambda p, q: np.mean(p) - np.mean(q))
    v = float(f(x, b)) if len(x) and len(b) else math.nan
    lo, hi = bootstrap_ci(f, [x, b], n_boot=n_boot, seed=seed)
    return v, lo, hi, min(n, len(b)), "bootstrap 95 %"


def check_cell(df, table: str, cell: dict, metric: str, n_boot: int = 2000) -> Check:
    v, lo, hi, n, how = measure(df, cell, cell.get("metric", metric), n_boot=n_boot)
    claimed = cell.get("claimed")
    ok = None
    if claimed is not None:
        claimed = float(claimed)
        ok = bool(lo <= claimed <= hi) if math.isfinite(lo) and math.isfinite(hi) else (
            bool(math.isinf(v) and math.isinf(claimed)) or (n > 0 and v == claimed))
    return Check(table, str(cell.get("cell")), claimed, v, lo, hi, n, ok, how, str(cell.get("missed") or ""))


def check_table(df, name: str, table: dict, n_boot: int = 2000) -> list[Check]:
    """Every claimed cell of a table; with no cells, every (condition, α) cell measured only."""
    metric = table.get("metric", "open_ratio")
    cells = [c for c in table.get("cells") or [] if "command" not in c]
    if not table.get("cells"):
        keys = df[["condition", "alpha"]].drop_duplicates().itertuples(index=False)
        cells = [{"cell": c if math.isnan(a) else f"{c} α={a:g}", "condition": c,
                  "alpha": None if math.isnan(a) else a} for c, a in keys]
    return [check_cell(df, name, c, metric, n_boot=n_boot) for c in cells]


# ----- running -----------------------------------------------------------------------------------------

def _quick_sweep(table: dict, out: Path) -> Path:
    """The table's sweep file, cut to its first `inits` init states (and `horizon`) when the table says so."""
    import yaml

    src = REPO / table["sweep"]
    if not src.is_file():
        raise FileNotFoundError(f"sweep file {table['sweep']!r} of this table does not exist (yet)")
    if "inits" not in table and "horizon" not in table:
        return src
    cfg = yaml.safe_load(src.read_text())
    for t in cfg["tasks"]:
        inits = t.get("inits", [0])
        inits = list(range(inits)) if isinstance(inits, int) else list(inits)
        t["inits"] = inits[: int(table.get("inits", len(inits)))]
    # Paired draws run draw i on episode i: fewer episodes, fewer draws.
    episodes = sum(len(t["inits"]) for t in cfg["tasks"]) * len(cfg.get("seeds", [0]))
    for c in cfg.get("conditions", []):
        if c.get("pair_draws") and c.get("draws", 0) > episodes:
            c["draws"] = episodes
    if "horizon" in table:
        cfg["horizon"] = int(table["horizon"])
    out.mkdir(parents=True, exist_ok=True)
    quick = out / "quick.yaml"
    quick.write_text(yaml.safe_dump(cfg, sort_keys=False, allow_unicode=True))
    return quick


def _bench(table: str, cell: dict, runs: dict | None = None) -> Check:
    """One benchmark cell; `runs` holds each command's output for the `reproduce` call, so cells that read
    several numbers from one benchmark run it once."""
    cmd, runs = cell["command"], {} if runs is None else runs
    t0 = time.perf_counter()
    if cmd not in runs:
        runs[cmd] = subprocess.run([sys.executable, *cmd.split()], capture_output=True, text=True, cwd=REPO)
    r = runs[cmd]
    m = re.search(cell["pattern"], r.stdout)
    v = float(m.group(1)) if m else math.nan
    ok = None
    if "target" in cell:
        op, bound = re.fullmatch(r"(>=|<=|>|<)\s*(-?[0-9.]+)", str(cell["target"])).groups()
        ok = bool(m) and _OPS[op](v, float(bound))
    how = f"one run, target {cell.get('target', '—')} ({time.perf_counter() - t0:.0f} s)"
    if not m:
        how += f"; no match for {cell['pattern']!r} (exit {r.returncode}): {r.stderr.strip()[-200:]}"
    claimed = cell.get("claimed")
    return Check(table, str(cell["cell"]), None if claimed is None else float(claimed), v, math.nan, math.nan, 1, ok,
                 how, str(cell.get("missed") or ""))


def reproduce(only: list[str] | None = None, out: str | Path = "runs/reproduce", workers: int = 2,
              claims: str | Path = CLAIMS, n_boot: int = 2000, log=print) -> list[Check]:
    """Run each selected table's quick sweep (resumable, into OUT/<table>) and check its claims."""
    from core.experiments.report import provenance_summary
    from core.experiments.store import ResultStore
    from core.experiments.sweep import run_sweep

    tables = load_claims(claims)
    names = list(tables) if not only else only
    unknown = [n for n in names if n not in tables]
    if unknown:
        raise ValueError(f"--only {unknown[0]!r}: no such table; known: {', '.join(tables)}")
    out = Path(out)
    checks: list[Check] = []
    runs: dict[str, subprocess.CompletedProcess] = {}
    for name in names:
        t = tables[name]
        t0 = time.perf_counter()
        got: list[Check] = []
        if t.get("sweep"):
            d = out / name
            # Failed rollouts (a worker killed for memory, say) are retried: a claim is checked on whole cells.
            stats = run_sweep(_quick_sweep(t, d), d, workers=workers, retry_failed=True, progress=False)
            df = ResultStore(d).rollouts()
            got += check_table(df, name, t, n_boot=n_boot)
            prov, mixed = provenance_summary(df)
            extra = f"; {stats['skipped']} of {stats['total']} rollouts reused from {d}" if stats["skipped"] else ""
            log(f"\n== {name}: {t.get('title', '')}\n   {stats['total']} rollouts in {d}{extra}; {prov}")
            for w in mixed:
                log(f"   warning: {w}")
        elif t.get("data"):  # measured once by its page's command: listed, not rerun, not counted as checked
            log(f"\n== {name}: {t.get('title', '')}\n   recorded from {t['data']}, not rerun "
                f"(rerun its page's command to remeasure)")
            for c in t.get("cells") or []:  # the recorded value as written, then its cell
                log(f"   recorded {str(c.get('claimed', '—')):>10}  {c.get('cell')}")
            continue
        else:
            log(f"\n== {name}: {t.get('title', '')}")
        got += [_bench(name, c, runs) for c in t.get("cells") or [] if "command" in c]
        log(f"   {'cell':<34} {'claimed':>10}  {'measured [95 % CI]':<30} {'n':>4}  verdict")
        for c in got:
            log("   " + c.line())
        log(f"   ({time.perf_counter() - t0:.0f} s)")
        checks += got
    return checks
