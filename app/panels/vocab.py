"""Value-vector vocabulary projection: type `L25:1187` or search a concept; top tokens of both signs.
Found neurons go to a dropdown; "add to steering" hands the pick on."""

from __future__ import annotations

import re

from app.panels import bars_html

_REF = re.compile(r"^\s*L(\d+):(\d+)\s*$")


def concept_search(weights, concept: str, top: int = 12) -> list[str]:
    """Neuron ids ("L25:1187") for a concept (assets/keywords.yaml), best first. The first call on a
    model projects every value vector (minutes), later ones read the on-disk cache."""
    from core.analysis.concepts import search
    from core.analysis.vocab import project_all

    return [h.neuron.id for h in search(project_all(weights, progress=False), concept, top=top)]


class VocabPanel:
    def __init__(self, gui, model, on_pick=None, k: int = 12):
        self.model, self.on_pick, self.k = model, on_pick, k
        self._weights = None
        with gui.add_folder("Vocabulary projection"):
            self.query = gui.add_text("neuron or concept", initial_value="L25:1187", hint="L25:1187 or a concept, e.g. fast")
            self.search = gui.add_button("search neurons")
            self.found = gui.add_dropdown("found", options=["–"], initial_value="–")
            self.add = gui.add_button("add to steering")
            self.out = gui.add_html("")
        self.search.on_click(lambda _: self.run(self.query.value))
        self.found.on_update(lambda _: self.project(self.found.value) if _REF.match(self.found.value) else None)
        self.add.on_click(lambda _: self.pick())

    def weights(self):
        if self._weights is None:
            self._weights = self.model.language_weights()
        return self._weights

    def run(self, text: str) -> None:
        text = text.strip()
        if _REF.match(text):
            self.found.options = [text]
            self.found.value = text
            self.project(text)
            return
        self.out.content = "<i>searching (the first search on a model projects all value vectors: ~2 min)…</i>"
        try:
            refs = concept_search(self.weights(), text)
        except Exception as e:
            self.out.content = f"<b>search failed:</b> {type(e).__name__}: {e}"
            return
        if not refs:
            self.out.content = f"<i>no neurons for {text!r}</i>"
            return
        self.found.options = refs
        self.found.value = refs[0]
        self.project(refs[0])

    def project(self, ref: str) -> None:
        from core.analysis.vocab import project_neuron

        m = _REF.match(ref)
        try:
            res = project_neuron(self.weights(), int(m.group(1)), int(m.group(2)), self.k)
        except (IndexError, ValueError) as e:
            self.out.content = f"<b>{e}</b>"
            return
        pos = [(r["token"], r["score"]) for r in res["pos"]]
        neg = [(r["token"], r["score"]) for r in res["neg"]]
        self.out.content = (f"<div id='vlalens-vocab' style='display:flex;gap:10px'>"
                            f"{bars_html(pos, '#2ca02c', 60, ref + ' (+)')}{bars_html(neg, '#d62728', 60, ref + ' (−)')}</div>")

    def pick(self) -> None:
        if self.on_pick and _REF.match(self.found.value):
            self.on_pick(self.found.value.strip())
