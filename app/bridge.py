"""The little browser-side glue viser 1.1 has no API for: stable element ids and the spec in the URL.

viser renders `add_html` content with innerHTML, so an `<img onerror>` runs a script in every tab
(an inline handler: globals go through `window.`, since `URL` there is `document.URL`),
replayed to tabs that open later and re-run whenever the content changes. The script
- gives inputs stable ids (`#vlalens-spec`, `#vlalens-alpha-L25-1187-`, …): viser's inputs carry no
  id, only a `<label for=UUID>` beside them, so we map UUID → id (tests and users select by these);
- keeps `?spec=` in the address bar equal to the current spec (history.replaceState, no reload),
  so a copied link carries the steering; a tab *opened* with `?spec=` types that spec into the spec
  box and presses "apply spec" once — the same path as a user, so it is checked the same way.
"""

from __future__ import annotations

import html
import json

_JS = r"""
(function(){
var W=window, ids=%(ids)s, cur=%(spec)s;
W.__vl_ids=ids;
function tag(){
  W.__vl_tagq=false;
  for (var u in W.__vl_ids){
    var lab=document.querySelector('label[for="'+u+'"]'); if(!lab) continue;
    var n=lab, el=null;
    while(n && n!==document.body && !el){ n=n.parentElement;
      el=n && (n.querySelector('[role=slider]')||n.querySelector('input:not([type=hidden]),textarea')); }
    if(el && el.id!==W.__vl_ids[u]) el.id=W.__vl_ids[u];
  }
}
if(!W.__vl_obs){
  W.__vl_obs=new MutationObserver(function(){ if(!W.__vl_tagq){ W.__vl_tagq=true; setTimeout(tag,150);} });
  W.__vl_obs.observe(document.body,{childList:true,subtree:true});
}
tag();
var u=new W.URL(W.location.href), want=u.searchParams.get('spec');
if(!W.__vl_url){
  W.__vl_url=true;
  if(want!==null && want!==cur){
    var tries=0;
    (function apply(){
      tag();
      var el=document.getElementById('vlalens-spec');
      var btn=Array.from(document.querySelectorAll('button')).find(function(b){return b.textContent.trim()==='apply spec';});
      if(!el||!btn){ if(++tries<400) setTimeout(apply,250); return; }
      Object.getOwnPropertyDescriptor(HTMLInputElement.prototype,'value').set.call(el,want);
      el.dispatchEvent(new W.Event('input',{bubbles:true}));
      setTimeout(function(){ btn.click(); },400);
    })();
    return;
  }
}
if(cur==='none') u.searchParams.delete('spec'); else u.searchParams.set('spec',cur);
if(u.toString()!==W.location.href) W.history.replaceState(null,'',u.toString());
})();
"""


class DomIds:
    """Stable ids for viser inputs plus the URL ⇄ spec sync, in one html widget (`attach(gui)`)."""

    def __init__(self):
        self.ids: dict[str, str] = {}
        self.spec = "none"
        self.handle = None

    def attach(self, gui) -> None:
        self.handle = gui.add_html(self.html())

    def name(self, handle, dom_id: str) -> None:
        self.ids[handle._impl.uuid] = dom_id  # the uuid viser puts in the input's <label for=…>
        self._refresh()

    def set_spec(self, spec: str) -> None:
        if spec != self.spec:
            self.spec = spec
            self._refresh()

    def html(self) -> str:
        js = _JS % dict(ids=json.dumps(self.ids), spec=json.dumps(self.spec))
        return f'<img alt="" src="data:image/gif;base64,invalid" style="display:none" onerror="{html.escape(js)}">'

    def _refresh(self) -> None:
        if self.handle is not None:
            self.handle.content = self.html()
