"""The embedding cache: a frozen backbone's features of a dataset's frames, computed once and memory-mapped.

* ``cache.py``: ``EmbeddingCache`` (build, resume or open one per dataset, camera view and backbone; read
  features by frame index), ``dataset_prompts``.
* ``build.py``: writing a cache's arrays (decode and encode the frames, resumable; seed from a prefix cache).
* ``plan.py``: ``default_directory`` (where a cache lives), ``view_bytes`` and ``plan_caches`` (which views fit on
  disk).
* ``cache_format.py``: its files (header, fp16 arrays, fingerprints, lock) and ``CacheError``.

``lcla-train --cache=true`` reads the backbone's features from here (``models.train_data.build_caches``).
"""
