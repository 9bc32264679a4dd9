"""Value-vector vocabulary projection: type `L25:1187` or search a concept; top tokens of both signs.
Found neurons are one click from the steering, with their side: `L25:1187-` is the value vector's
negative side (a clamp to α writes −α there), the side whose tokens matched."""

from __future__ import annotations

import html

from app.panels import bars_html
from core.models.names import NeuronRef

NOTHING = "–"


def vlm_neuron(text: str) -> NeuronRef | None:
    """A VLM neuron ref ("L25:1187-", the one spelling: core.models.names) or None for anything else."""
    try:
        ref = NeuronRef.parse(text)
    except ValueError:
        return None
    return ref if ref.module == "vlm" else None


def concept_search(weights, concept: str, top: int = 8) -> list[str]:
    """Signed neuron refs ("L25:1187-") for a concept (assets/keywords.yaml), best first. The first call
    on a model projects every value vector (minutes), later ones read the on-disk cache."""
    from core.analysis.concepts import search
    from core.analysis.vocab import project_all

    return [str(h.neuron) for h in search(project_all(weights, progress=False), concept, top=top)]


class VocabPanel:
    def __init__(self, gui, model, on_pick=None, k: int = 10):
        self.model, self.on_pick, self.k = model, on_pick, k
        self._weights = None
        self.query = gui.add_text("neuron or concept", initial_value="L25:1187", hint="L25:1187 or a concept, e.g. fast")
        self.search = gui.add_button("search neurons")
        self.picks = gui.add_button_group("add", options=[NOTHING], hint="add to steering, with this side")
        self.found = gui.add_dropdown("show", options=[NOTHING], initial_value=NOTHING)
        self.out = gui.add_html("")
        self.search.on_click(lambda _: self.run(self.query.value))
        self.found.on_update(lambda _: self.project(self.found.value) if vlm_neuron(self.found.value) else None)
        self.picks.on_click(lambda e: self.pick(e.target.value))

    def weights(self):
        if self._weights is None:
            self._weights = self.model.language_weights()
        return self._weights

    def run(self, text: str) -> None:
        text = text.strip()
        ref = vlm_neuron(text)
        if ref:
            self._show([ref.unsigned, ref.unsigned + "-"], ref.unsigned)
            return
        from core.progress import listen

        def hear(what: str, done: int, total: int) -> None:
            self.out.content = f"<i>searching {html.escape(text)!r}: {html.escape(what)} · {done}/{total}</i>"

        self.out.content = "<i>searching (the first search on a model projects all value vectors: minutes)…</i>"
        try:
            with listen(hear):
                refs = concept_search(self.weights(), text)
        except Exception as e:
            self.out.content = f"<b>search failed:</b> {type(e).__name__}: {e}"
            return
        if not refs:
            self.out.content = f"<i>no neurons for {text!r}</i>"
            return
        self._show(refs, refs[0])

    def _show(self, refs: list[str], first: str) -> None:
        self.picks.options = refs
        self.found.options = refs
        unchanged = self.found.value == first
        self.found.value = first  # a change projects it (on_update)
        if unchanged:
            self.project(first)

    def project(self, ref: str) -> None:
        from core.analysis.vocab import project_neuron

        n = vlm_neuron(ref)
        if n is None:
            return
        try:
            res = project_neuron(self.weights(), n.layer, n.index, self.k)
        except (IndexError, ValueError) as e:
            self.out.content = f"<b>{e}</b>"
            return
        base = n.unsigned
        pos = [(r["token"], r["score"]) for r in res["pos"]]
        neg = [(r["token"], r["score"]) for r in res["neg"]]
        self.out.content = (f"<div id='vlalens-vocab'>{bars_html(pos, '#2ca02c', base + ' (+)')}"
                            f"{bars_html(neg, '#d62728', base + ' (−)')}</div>")

    def pick(self, ref: str) -> None:
        if self.on_pick and vlm_neuron(ref):
            self.on_pick(ref.strip(), 5.0)
