"""The safety filter's C (:mod:`.c_source`, :mod:`.c_loop`) and its ``[safety]`` section
(:mod:`.spec`); its math is :mod:`petal.law.barrier`, :mod:`petal.law.safety_filter` and
:mod:`petal.law.filtered_law` (docs/safety.md)."""
