"""VLN-CE's instruction vocabulary: the ``instruction_vocab`` an R2R file carries and the token ids of its episodes."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from plugnav.core import Episode

VOCAB_SPECIALS = ("<pad>", "<unk>")  # first entries of a written word_list, as in VLN-CE's vocabulary
_WORD = re.compile(r"[\w']+|[^\w\s]")  # words and single punctuation marks, for the word_list
INSTRUCTION_TOKENS = 200  # length of instruction_tokens in VLN-CE's R2R files (padded with PAD_INDEX)


def vocab_of(episodes: Sequence[Episode]) -> dict[str, Any]:
    """The ``instruction_vocab`` :func:`save_episodes` writes for ``episodes``."""
    return instruction_vocab(_word_list(episode.instruction_text for episode in episodes))


def with_tokens(episodes: Sequence[Episode]) -> list[Episode]:
    """``episodes`` with their instructions indexed in the vocabulary of the file they will be saved in."""
    vocab = vocab_of(episodes)
    return [replace(e, instruction_tokens=tokens(e.instruction_text, vocab)) for e in episodes]


def instruction_vocab(word_list: Sequence[str]) -> dict[str, Any]:
    """VLN-CE's ``instruction_vocab`` for ``word_list`` (whose first two entries are ``<pad>`` and ``<unk>``)."""
    index = {word: i for i, word in enumerate(word_list)}
    return {
        "word_list": list(word_list),
        "word2idx_dict": index,
        "itos": list(word_list),
        "stoi": index,
        "num_vocab": len(word_list),
        "UNK_INDEX": index[VOCAB_SPECIALS[1]],
        "PAD_INDEX": index[VOCAB_SPECIALS[0]],
    }


def tokens(text: str, vocab: Mapping[str, Any]) -> tuple[int, ...]:
    """``text``'s words indexed in ``vocab`` (unknown ones as ``UNK_INDEX``), padded to ``INSTRUCTION_TOKENS``."""
    index, unk, pad = vocab["word2idx_dict"], vocab["UNK_INDEX"], vocab["PAD_INDEX"]
    ids = [index.get(word, unk) for word in _WORD.findall(text.lower())][:INSTRUCTION_TOKENS]
    return tuple(ids + [pad] * (INSTRUCTION_TOKENS - len(ids)))


def _word_list(texts: Iterable[str]) -> list[str]:
    words = {word for text in texts for word in _WORD.findall(text.lower())}
    return list(VOCAB_SPECIALS) + sorted(words - set(VOCAB_SPECIALS))
