"""The language module's evaluation data: seeded generators of NL -> XDL pairs and Action Reasoner scenes.

Nothing under ``services/`` imports these modules (tests/test_import_cycles.py checks it): they are what
``bench/llm.py`` measures the service on and what ``training/lora.py`` trains an adapter on, not part of it.

- ``templates``: the sampler every split shares (steps first, then a feasible inventory, then the text),
  and the template splits ``train``, ``iid``, ``heldout`` and ``novel``;
- ``indirect``, ``passive``, ``notebook``, ``sop``, ``chatty``, ``structures`` (with ``structure_forms`` and
  ``structure_words``): hand-written development splits, each in one chemist's style;
- ``blind``: the test split, never tuned on;
- ``reasoner_scenes``: Action Reasoner scenes with independently computed labels.

A split's seed stream has a name of its own (``xdl/fair/{seed}``, ``xdl/dev2/{seed}``, ...): the name is part
of the seed, so it stays as it is, and the samples of every seed stay the same (tests/llm/test_split_digests.py
compares them with the digests committed in ``digests.json``).
"""
