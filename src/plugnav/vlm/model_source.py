"""Where a ``vlm.model`` comes from, decided before transformers tries: a checkpoint folder, the cache, or the hub.

transformers, given a name it cannot find, retries the hub for minutes when there is no network and then
fails with a traceback. These checks answer at once, in one line, with what to pass instead.
"""

from __future__ import annotations

from pathlib import Path

from plugnav.errors import ConfigError, PlugnavError
from plugnav.folders import CHECKPOINT, MODEL, check_input
from plugnav.vlm.checkpoints import check_loadable, checkpoint_kind

HUB_PROBE_TIMEOUT_S = 4.0  # how long to wait for the hub before saying it cannot be reached (a decision within 10 s)


def looks_like_path(name: str) -> bool:
    """``name`` is meant as a folder: it exists, or is written like a path (absolute, ./, ~, deeper than org/name)."""
    written_as_path = name.startswith(("/", ".", "~")) or name.count("/") > 1 or "\\" in name
    return written_as_path or Path(name).expanduser().exists()


def resolve_model_source(name: str, *, key: str = "vlm.model") -> bool:
    """Check that ``name`` can be loaded; True when it must come from the local cache only (no hub to reach).

    Raises:
        ConfigError: a folder that holds no checkpoint, a path that does not exist, or a hub id that is neither in
            the local cache nor reachable (or ``HF_HUB_OFFLINE`` is set).
    """
    if looks_like_path(name):
        folder = Path(name).expanduser()
        if not folder.exists():
            raise ConfigError(f"{key}: {folder} does not exist; pass a checkpoint folder or a hub id")
        if not folder.is_dir():
            raise ConfigError(f"{key}: {folder} is a file; pass a checkpoint folder or a hub id")
        try:
            check_input(folder, (MODEL, CHECKPOINT), flag=key)
        except PlugnavError as exc:  # a model setting that is wrong: a ConfigError like the others here
            raise ConfigError(str(exc)) from None
        checkpoint_kind(str(folder), key=key)  # raises, in one line, for a folder that holds no checkpoint
        check_loadable(folder, key=key)
        return False
    if not _valid_repo_id(name):
        raise ConfigError(
            f"{key}: '{name}' is neither an existing folder nor a hub id (ORG/NAME); pass a checkpoint folder or a "
            "hub id"
        )
    from huggingface_hub import constants, try_to_load_from_cache

    cached = try_to_load_from_cache(name, "config.json")
    if isinstance(cached, str):
        return constants.HF_HUB_OFFLINE or not _hub_reachable(name, key)
    if constants.HF_HUB_OFFLINE:
        raise ConfigError(
            f"{key}: '{name}' is not in the local Hugging Face cache and HF_HUB_OFFLINE is set; download it "
            "where there is internet (huggingface-cli download NAME), pass a local folder (e.g. one written by "
            "`plugnav vlm make-tiny --out DIR`), or use --vlm openai with a server"
        )
    if not _hub_reachable(name, key):
        raise ConfigError(
            f"{key}: '{name}' is not in the local Hugging Face cache and the hub cannot be reached within "
            f"{HUB_PROBE_TIMEOUT_S:g} s; download it where there is internet, pass a local folder (e.g. one written "
            "by `plugnav vlm make-tiny --out DIR`), or use --vlm openai with a server"
        )
    return False


def _valid_repo_id(name: str) -> bool:
    from huggingface_hub.utils import HFValidationError, validate_repo_id

    try:
        validate_repo_id(name)
    except HFValidationError:
        return False
    return True


def _hub_reachable(name: str, key: str = "vlm.model") -> bool:
    from huggingface_hub import HfApi
    from huggingface_hub.errors import RepositoryNotFoundError

    try:
        HfApi().model_info(name, timeout=HUB_PROBE_TIMEOUT_S)
    except RepositoryNotFoundError:
        raise ConfigError(f"{key}: the hub has no model '{name}' (or it is private)") from None
    except Exception:  # no route, DNS, refused, timeout (httpx's errors are not OSErrors), a proxy's error page
        return False
    return True
