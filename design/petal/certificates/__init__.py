"""Proofs about a design (docs/verdicts.md): the symbolic certificate that under the nominal
model every level's closed loop is exactly ṡ_k = −K_k sw(s_k) (:mod:`.symbolic`), and the
interval certificate that K_k − sup|Δ_k| ≥ η over declared parameter and state boxes
(:mod:`.interval`, boxes declared in ``[certificate]``, :mod:`petal.design.certificate`)."""
