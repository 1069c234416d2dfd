"""``load_backbone``: a frozen backbone from a Hugging Face id or a local ``save_pretrained`` directory.

One path for every source: the name is resolved to a local snapshot directory (a directory given as a
path, a checkpoint shipped in ``models/backbones/checkpoints/<name>`` such as ``lcla-tiny``,
or the Hugging Face cache under ``HF_HOME`` for a Hub id), the directory is checked, and the model,
image processor and tokenizer are loaded from it with ``transformers``' Auto classes
(``local_files_only``, safetensors only, never ``trust_remote_code``). With ``HF_HUB_OFFLINE=1`` a Hub id
that is not in the cache fails at once, without any network attempt, saying how to point at a snapshot.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lcla_data.hub import hub_offline

from .base import BackboneError
from .families import FAMILIES, checkpoint_identity, text_preprocessing

if TYPE_CHECKING:
    import torch

    from .base import Backbone

logger = logging.getLogger(__name__)

EMBEDDED_DIR = Path(__file__).resolve().parent / "checkpoints"  # backbones shipped with lcla, by name
CONFIG_FILE = "config.json"
IMAGE_PROCESSOR_FILES = ("preprocessor_config.json", "processor_config.json")
TOKENIZER_FILES = ("tokenizer.json", "tokenizer_config.json", "spiece.model")
# Hub files a backbone needs: configs, safetensors weights and tokenizer files (never pickled weights).
HUB_PATTERNS = ["*.json", "*.safetensors", "*.model", "*.txt"]


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """``exc`` as ``Type: message`` on one line (huggingface_hub's messages span several)."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:limit]}{'...' if len(text) > limit else ''}"


def hub_cache_dir() -> Path:
    """The Hugging Face hub cache as the environment names it now (``HF_HUB_CACHE``, else ``HF_HOME/hub``)."""
    if os.environ.get("HF_HUB_CACHE"):
        return Path(os.environ["HF_HUB_CACHE"]).expanduser()
    if os.environ.get("HF_HOME"):
        return Path(os.environ["HF_HOME"]).expanduser() / "hub"
    from huggingface_hub import constants

    return Path(constants.HF_HUB_CACHE)


def _looks_like_path(name: str) -> bool:
    return name.startswith((".", "/", "~")) or name.count("/") > 1 or os.sep != "/" and os.sep in name


def resolve_snapshot(name_or_path: str | os.PathLike) -> Path:
    """The local directory holding ``name_or_path``'s files (a path, a shipped name or a cached Hub id)."""
    name = str(name_or_path)
    path = Path(name).expanduser()
    if path.is_dir():
        return path
    if path.exists():
        raise BackboneError(
            f"{name}: is a file; expected a backbone directory (written by save_pretrained) or a Hugging Face id"
        )
    if (EMBEDDED_DIR / name).is_dir():
        return EMBEDDED_DIR / name
    if _looks_like_path(name):
        raise BackboneError(f"{name}: no such directory; expected a backbone directory (written by save_pretrained)")
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import HFValidationError, LocalEntryNotFoundError

    offline = hub_offline()
    try:
        return Path(
            snapshot_download(name, allow_patterns=HUB_PATTERNS, local_files_only=offline, cache_dir=hub_cache_dir())
        )
    except HFValidationError as exc:
        raise BackboneError(f"{name}: neither a directory nor a valid Hugging Face id ({_one_line(exc)})") from exc
    except LocalEntryNotFoundError as exc:
        if offline:
            raise BackboneError(
                f"{name}: not on disk and HF_HUB_OFFLINE=1 forbids downloading it; pass the path of a local "
                f"snapshot directory (config.json, *.safetensors, tokenizer and preprocessor files) instead of the "
                f"id, or set HF_HOME to a cache that holds it (looked in {hub_cache_dir()})"
            ) from exc
        raise BackboneError(
            f"{name}: could not download it from the Hugging Face Hub ({_one_line(exc)}); pass the "
            f"path of a local snapshot directory, or set HF_HOME to a cache that holds it"
        ) from exc
    except OSError as exc:  # network and HTTP errors of huggingface_hub derive from OSError
        raise BackboneError(
            f"{name}: could not download it from the Hugging Face Hub ({_one_line(exc)}); pass the "
            f"path of a local snapshot directory instead"
        ) from exc


def read_model_type(directory: Path) -> str:
    """The ``model_type`` in ``directory/config.json``, checked to be a known family."""

    config_path = directory / CONFIG_FILE
    if not config_path.is_file():
        raise BackboneError(
            f"{directory}: missing {CONFIG_FILE}; expected a backbone directory written by "
            f"save_pretrained (config.json, weights, image processor and tokenizer files)"
        )
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as exc:
        raise BackboneError(f"{config_path}: not valid JSON ({exc})") from exc
    model_type = config.get("model_type") if isinstance(config, dict) else None
    if model_type not in FAMILIES:
        raise BackboneError(
            f"{config_path}: field 'model_type' is {model_type!r}, expected one of the backbone "
            f"families {sorted(FAMILIES)}"
        )
    return model_type


def check_directory(directory: Path) -> str:
    """Raise naming ``directory`` and the missing part unless it holds a whole backbone; return its family."""
    model_type = read_model_type(directory)
    if not any((directory / f).is_file() for f in IMAGE_PROCESSOR_FILES):
        raise BackboneError(
            f"{directory}: missing image processor config; expected one of "
            f"{list(IMAGE_PROCESSOR_FILES)} (save the image processor with save_pretrained)"
        )
    if not any((directory / f).is_file() for f in TOKENIZER_FILES):
        raise BackboneError(
            f"{directory}: missing tokenizer; expected one of {list(TOKENIZER_FILES)} "
            f"(save the tokenizer with save_pretrained)"
        )
    if not any(directory.glob("*.safetensors")):
        raise BackboneError(
            f"{directory}: no *.safetensors weights; expected model.safetensors (or shards); "
            f"pickled weights (*.bin) are never loaded"
        )
    return model_type


def embedded_name(directory: Path) -> str | None:
    """The name of a backbone shipped with lcla (``lcla-tiny``) when ``directory`` is one, else None."""
    return directory.name if directory.resolve().parent == EMBEDDED_DIR else None


def snapshot_text_preprocessing(directory: Path, model_type: str, tokenizer: Any, name_or_path: str) -> Any:
    """The ``TextPreprocessing`` of the snapshot in ``directory`` (reads its config, no weights)."""

    config = json.loads((directory / CONFIG_FILE).read_text())
    identity = embedded_name(directory) or checkpoint_identity(model_type, tokenizer, name_or_path)
    return text_preprocessing(
        identity, FAMILIES[model_type].text_padding, config["text_config"]["max_position_embeddings"]
    )


def tokenizer_step_settings(name_or_path: str | os.PathLike) -> dict[str, Any]:
    """Arguments of the policies' tokenizer step (lerobot's ``TokenizerProcessorStep`` that lower-cases where
    the checkpoint was trained on lower-cased text: ``models.policies.common.processor_common``) that tokenize
    exactly as the backbone's ``encode_text`` does: the snapshot directory (its tokenizer), ``max_length`` (the
    text tower's positions), the family's ``padding``, ``padding_side`` and ``lowercase``. Reads configs, no
    weights."""
    from transformers import AutoTokenizer

    directory = resolve_snapshot(name_or_path)
    model_type = check_directory(directory)
    tokenizer = AutoTokenizer.from_pretrained(directory, trust_remote_code=False)
    text = snapshot_text_preprocessing(directory, model_type, tokenizer, str(name_or_path))
    return {
        "tokenizer_name": str(directory),
        "max_length": text.max_length,
        "padding": text.padding,
        "padding_side": text.padding_side,
        "lowercase": text.lowercase,
    }


def load_backbone(
    name_or_path: str | os.PathLike,
    family: str | None = None,
    device: str | torch.device = "cpu",
    dtype: str | torch.dtype = "float32",
) -> Backbone:
    """A frozen ``Backbone`` from a Hugging Face id or a local ``save_pretrained`` directory.

    ``family`` (``siglip``, ``siglip2``, ``clip``), when given, must match the directory's ``model_type``;
    ``dtype`` is a torch dtype or its name (``float32``, ``bfloat16``, ``float16``).
    """
    import torch

    if family is not None and family not in FAMILIES:
        raise BackboneError(f"family: unknown backbone family {family!r}, expected one of {sorted(FAMILIES)}")
    directory = resolve_snapshot(name_or_path)
    model_type = check_directory(directory)
    if family is not None and family != model_type:
        raise BackboneError(
            f"{directory / CONFIG_FILE}: model_type is {model_type!r}, expected {family!r} (the family asked for)"
        )
    torch_dtype = getattr(torch, dtype) if isinstance(dtype, str) else dtype
    if not isinstance(torch_dtype, torch.dtype):
        raise BackboneError(f"dtype: expected a torch dtype or its name (float32, bfloat16, float16), found {dtype!r}")

    from transformers import AutoImageProcessor, AutoModel, AutoTokenizer

    common = {"local_files_only": True, "trust_remote_code": False}
    try:
        model = AutoModel.from_pretrained(directory, dtype=torch_dtype, use_safetensors=True, **common)
    except (OSError, ValueError) as exc:
        raise BackboneError(f"{directory}: transformers could not load the model ({_one_line(exc)})") from exc
    try:
        image_processor = AutoImageProcessor.from_pretrained(directory, **common)
    except (OSError, ValueError) as exc:
        raise BackboneError(f"{directory}: transformers could not load the image processor ({_one_line(exc)})") from exc
    try:
        tokenizer = AutoTokenizer.from_pretrained(directory, **common)
    except (OSError, ValueError, ImportError) as exc:
        raise BackboneError(f"{directory}: transformers could not load the tokenizer ({_one_line(exc)})") from exc
    backbone = FAMILIES[model_type](
        model, image_processor, tokenizer, name_or_path=str(name_or_path), identity=embedded_name(directory)
    )
    backbone.to(device)
    logger.info(
        "backbone %s (%s, family %s, %s): %s; text %s",
        name_or_path,
        backbone.label,
        model_type,
        directory,
        backbone.dims,
        backbone.text,
    )
    return backbone
