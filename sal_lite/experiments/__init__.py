"""The experiments of the paper, one module per table (paper §4; tables numbered as in the LaTeX).

* :mod:`.paper` — the paper's numbers and each ordering's wording (the only copy);
* :mod:`.results` — typed results (:class:`~.results.Row`, :class:`~.results.Table`,
  :class:`~.results.Results`) and their one JSON layout (``sal_lite.table/1``, percent);
* :mod:`.partial_labels` — Table 1: training on partial labels, FrankenFrustum (+mix), GT;
* :mod:`.linear_probe` — Table 3: linear probe with / without the token loss;
* :mod:`.zero_shot` — Table 4: pseudo-label rows (SAM, +erosion, +DBS filter / replace, SAL
  model) and zero-shot LPS (SAL vs the lifted SAM+DBS+CLIP baseline);
* :mod:`.prompt_engineering` — Table A.2: prompt lists vs bare class names;
* :mod:`.report` — the orderings checked on our numbers.

Modules are imported on use (``from sal_lite.experiments import zero_shot``): this package
sits above every pipeline stage and imports none at import time.
"""
