"""The embedding cache: a frozen backbone's features of a dataset's frames, computed once and memory-mapped.

* ``cache.py``: ``EmbeddingCache`` (build, resume or open one per dataset, camera view and backbone; read
  features by frame index), ``plan_caches`` (which views fit on disk), ``dataset_prompts``.
* ``cache_format.py``: its files (header, fp16 arrays, fingerprints, lock) and ``CacheError``.

``lcla-train --cache=true`` reads the backbone's features from here (``models.train.build_caches``).
"""
