"""How ``lcla-tiny``, the shipped backbone (``models/backbones/checkpoints/lcla-tiny``), was made and measured.

* ``views.py``: ``RoomViewer``, posed ego-camera renders of a room with what their segmentation shows.
* ``corpus.py``: the pretraining corpus, captioned frames of procedural rooms (never Room A or B).
* ``pretrain.py``: ``lcla-pretrain-backbone``, tokenizer and SigLIP sigmoid-loss pretraining (resumable), from
  ``architecture.py`` (``TinyModelConfig``, the model and its tokenizer), ``objective.py`` (batches of a few rooms,
  each frame's positive captions, the sigmoid loss), ``validation.py`` (held-out loss and label top-1),
  ``schedule.py`` (warm-up and cosine, re-stretched on a resume) and ``checkpoint.py`` (the resumable state).
* ``probe.py``: ``lcla-backbone-probe``, goal-label top-1 of any backbone on Room A / Room B frames.

Unlike ``models.backbones`` this reaches into the simulator (``recorders.sim``); docs/lcla_tiny.md.
"""
