"""An ORB bag-of-visual-words vocabulary (flat, DBoW2-style TF-IDF weighting).

Words are binary ORB centroids: k-means on the descriptors' bits (scikit-learn
MiniBatchKMeans; the squared Euclidean distance between bit vectors is their Hamming
distance) and a majority vote per bit (the binarised mean), as DBoW2's k-majority.
Descriptors are assigned to words by Hamming nearest neighbour (OpenCV BFMatcher).
Stored as an .npz file: words, idf, and what it was trained on.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from slam.config import VocabularyConfig

DEFAULT_VOCABULARY = "orb_vocab.npz"
FORMAT_VERSION = 1


@dataclass
class BowVector:
    """A sparse L1-normalised TF-IDF vector: sorted word ids and their weights."""

    words: np.ndarray  # (M,) int64, sorted, unique
    weights: np.ndarray  # (M,) float64, sum 1

    def __len__(self) -> int:
        return len(self.words)

    def score(self, other: BowVector) -> float:
        """DBoW2's L1 similarity 1 - |a - b|_1 / 2, which for L1-normalised vectors is sum(min(a, b))."""
        common, ia, ib = np.intersect1d(self.words, other.words, assume_unique=True, return_indices=True)
        if len(common) == 0:
            return 0.0
        return float(np.minimum(self.weights[ia], other.weights[ib]).sum())


@dataclass
class Vocabulary:
    words: np.ndarray  # (K, 32) uint8 binary centroids
    idf: np.ndarray  # (K,) float64, log(N / n_w)
    sources: list[str] = field(default_factory=list)
    n_training_images: int = 0

    def __post_init__(self) -> None:
        self.words = np.ascontiguousarray(self.words, dtype=np.uint8)
        self.idf = np.asarray(self.idf, dtype=np.float64)
        if self.words.ndim != 2 or self.words.shape[1] != 32 or len(self.idf) != len(self.words):
            raise ValueError("vocabulary needs (K, 32) uint8 words and K idf weights")
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def __len__(self) -> int:
        return len(self.words)

    def quantize(self, descriptors: np.ndarray) -> np.ndarray:
        """Word id (int64) of each descriptor."""
        if len(descriptors) == 0:
            return np.zeros(0, np.int64)
        matches = self._matcher.match(np.ascontiguousarray(descriptors, dtype=np.uint8), self.words)
        ids = np.empty(len(descriptors), np.int64)
        for m in matches:
            ids[m.queryIdx] = m.trainIdx
        return ids

    def transform(self, descriptors: np.ndarray) -> BowVector:
        """TF-IDF bag of words of one image's descriptors."""
        ids = self.quantize(descriptors)
        if len(ids) == 0:
            return BowVector(np.zeros(0, np.int64), np.zeros(0))
        words, counts = np.unique(ids, return_counts=True)
        w = counts / len(ids) * self.idf[words]
        total = w.sum()
        if total <= 0:
            return BowVector(np.zeros(0, np.int64), np.zeros(0))
        return BowVector(words, w / total)

    # ------------------------------------------------------------------ files
    def save(self, path: Path | str) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            format_version=np.int64(FORMAT_VERSION),
            words=self.words,
            idf=self.idf,
            sources=np.array(self.sources, dtype=str),
            n_training_images=np.int64(self.n_training_images),
        )

    @classmethod
    def load(cls, path: Path | str) -> Vocabulary:
        """Load a vocabulary file; a clear error naming the file and field if it is not one."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                version = int(data["format_version"])
                if version != FORMAT_VERSION:
                    raise ValueError(f"format_version {version}, expected {FORMAT_VERSION}")
                vocab = cls(
                    words=data["words"],
                    idf=data["idf"],
                    sources=[str(s) for s in data["sources"]],
                    n_training_images=int(data["n_training_images"]),
                )
        except FileNotFoundError as exc:
            raise ValueError(f"{path}: vocabulary file not found") from exc
        except KeyError as exc:
            raise ValueError(f"{path}: not a vocabulary file (missing field {exc})") from exc
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a valid vocabulary file ({exc})") from exc
        if not np.all(np.isfinite(vocab.idf)):
            raise ValueError(f"{path}: field 'idf' has non-finite values")
        return vocab

    @classmethod
    def default(cls) -> Vocabulary:
        """The vocabulary shipped with the package (see slam/data/README.md for its training data)."""
        ref = resources.files("slam") / "data" / DEFAULT_VOCABULARY
        with resources.as_file(ref) as path:
            return cls.load(path)


def train_vocabulary(
    images: Iterable[np.ndarray],
    detect: Callable[[np.ndarray], np.ndarray],
    cfg: VocabularyConfig | None = None,
    sources: list[str] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Vocabulary:
    """Cluster the ORB descriptors of `images` into words and weight them by inverse document frequency.

    detect: image -> (N, 32) uint8 descriptors. progress: called with the number of images done.
    """
    from sklearn.cluster import MiniBatchKMeans
    from threadpoolctl import threadpool_limits

    cfg = cfg or VocabularyConfig()
    per_image: list[np.ndarray] = []
    for k, img in enumerate(images, start=1):
        desc = detect(img)
        if len(desc):
            per_image.append(desc)
        if progress is not None:
            progress(k)
    if not per_image:
        raise ValueError("no ORB descriptors in the training images")
    all_desc = np.concatenate(per_image)
    if len(all_desc) < cfg.n_words:
        raise ValueError(f"{len(all_desc)} descriptors are too few for {cfg.n_words} words")
    rng = np.random.default_rng(cfg.seed)
    if len(all_desc) > cfg.max_descriptors:
        all_desc = all_desc[rng.choice(len(all_desc), cfg.max_descriptors, replace=False)]
    bits = np.unpackbits(all_desc, axis=1).astype(np.float32)
    km = MiniBatchKMeans(
        n_clusters=cfg.n_words, batch_size=cfg.batch_size, random_state=cfg.seed, n_init=1, max_iter=50
    )
    with threadpool_limits(limits=cfg.n_threads):  # OpenMP oversubscription slows k-means 10x here
        km.fit(bits)
    words = np.packbits(km.cluster_centers_ >= 0.5, axis=1)
    words = np.unique(words, axis=0)  # majority votes of near-identical clusters may coincide
    vocab = Vocabulary(
        words, np.ones(len(words)), sources=list(sources or []), n_training_images=len(per_image)
    )
    doc_freq = np.zeros(len(words))
    for desc in per_image:
        doc_freq[np.unique(vocab.quantize(desc))] += 1
    # words no training image used get the idf of a word seen once
    vocab.idf = np.log(len(per_image) / np.maximum(doc_freq, 1.0))
    return vocab
