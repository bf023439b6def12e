"""One entry point for VLN-CE episode files of either layout: R2R-CE (``R2R_VLNCE_v1-3``) or RxR-CE (``RxR_VLNCE_v0``).

The layout is read off the content (RxR's instructions carry a language and an instruction id), so a file is
read once whichever it is.
"""

from __future__ import annotations

from pathlib import Path

from plugnav.core import Episode
from plugnav.data.r2r import PathLike, attach_gt, parse_document, read_document
from plugnav.data.rxr import ALL_LANGUAGES, is_rxr_document, languages_of, parse_rxr_document
from plugnav.errors import EpisodeFormatError


def load_episode_file(
    path: PathLike, *, gt_path: PathLike | None = None, language: str = ALL_LANGUAGES, limit: int | None = None
) -> list[Episode]:
    """The episodes of an R2R-CE or RxR-CE file in file order; ``language`` filters RxR-CE instructions.

    Raises:
        EpisodeFormatError: a broken file, a ``language`` other than ``"all"`` for an R2R-CE file (its
            instructions have no language), or one the RxR-CE file has no instruction in.
    """
    source = Path(path)
    document = read_document(source)
    if not is_rxr_document(document):
        if language != ALL_LANGUAGES:
            raise EpisodeFormatError(
                f"{source}: a language filter ({language}) needs an RxR-CE file; this one is R2R-CE (no languages)"
            )
        episodes = parse_document(source, document)
    else:
        episodes = parse_rxr_document(source, document, language=language)
        if not episodes and language != ALL_LANGUAGES:
            held = languages_of(parse_rxr_document(source, document))
            listing = ", ".join(f"{k} {v}" for k, v in held.items()) or "none"
            raise EpisodeFormatError(f"{source}: no instruction in {language}; the file holds {listing}")
    if gt_path is not None:
        episodes = attach_gt(source, episodes, Path(gt_path))
    return episodes if limit is None else episodes[:limit]
