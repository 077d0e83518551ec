"""The vision encoder phi: unpaired cross-embodiment training and retrieval evaluation.

Public API (import from here):

* ``EncoderConfig``, ``preset(name, **overrides)``  -- configuration (``config.py``)
* ``Encoder``                                      -- the model (``model.py``)
* ``train(cfg, data_dir, demonstrator, out)``     -- train/resume a run (``trainer.py``)
* ``load_encoder(run) -> (model, cfg, step)``     -- the latest checkpoint
* ``EncoderRunner.load(run).embed(frames)``        -- inference (``runner.py``; what the service uses)
* ``embed_video(model, frames) -> [T, D]``        -- one uint8 video ``[T, H, W, 3]``
* ``embed_dataset(run, data_dir)`` / ``load_embeddings(run, data_dir, split, demonstrator)``
  -- cached ``.npz`` per split (``embed.py`` documents the format)
* ``evaluate_run(run, data_dir, demonstrators)``  -- top-1 retrieval accuracy (``evaluate.py``)

Modules import torch; import this package lazily from command-line code.
"""

from training.encoder.config import PRESETS, EncoderConfig, preset
from training.encoder.embed import cache_dir, embed_dataset, embed_video, load_embeddings
from training.encoder.evaluate import evaluate_run
from training.encoder.model import Encoder, load_encoder
from training.encoder.trainer import train

__all__ = [
    "PRESETS",
    "Encoder",
    "EncoderConfig",
    "cache_dir",
    "embed_dataset",
    "embed_video",
    "evaluate_run",
    "load_embeddings",
    "load_encoder",
    "preset",
    "train",
]
