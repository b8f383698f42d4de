"""The key-frame database: an inverted index from visual word to (key frame, weight)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from slam.vocabulary import BowVector


class KeyframeDatabase:
    """Bag-of-words vectors of key frames, queried through an inverted index (DBoW2's L1 score)."""

    def __init__(self) -> None:
        self._index: dict[int, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
        self.vectors: dict[int, BowVector] = {}

    def __len__(self) -> int:
        return len(self.vectors)

    def add(self, keyframe_id: int, bow: BowVector) -> None:
        if keyframe_id in self.vectors:
            raise ValueError(f"key frame {keyframe_id} is already in the database")
        self.vectors[keyframe_id] = bow
        for w, v in zip(bow.words.tolist(), bow.weights.tolist(), strict=True):
            ids, weights = self._index[w]
            ids.append(keyframe_id)
            weights.append(v)

    def query(self, bow: BowVector, exclude_from_id: int | None = None) -> list[tuple[int, float]]:
        """Key frames sharing a word with `bow`, best first, as (id, score).

        exclude_from_id: leave out key frames with this id or higher (the recent ones).
        """
        ids_parts, score_parts = [], []
        for w, q in zip(bow.words.tolist(), bow.weights.tolist(), strict=True):
            entry = self._index.get(w)
            if entry is None:
                continue
            ids = np.asarray(entry[0], dtype=np.int64)
            ids_parts.append(ids)
            score_parts.append(np.minimum(np.asarray(entry[1]), q))
        if not ids_parts:
            return []
        ids = np.concatenate(ids_parts)
        scores = np.concatenate(score_parts)
        if exclude_from_id is not None:
            keep = ids < exclude_from_id
            ids, scores = ids[keep], scores[keep]
        if len(ids) == 0:
            return []
        uniq, inv = np.unique(ids, return_inverse=True)
        total = np.bincount(inv, weights=scores)
        order = np.argsort(-total, kind="stable")
        return [(int(uniq[k]), float(total[k])) for k in order]
