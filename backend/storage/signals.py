"""A run's signals as stored: per channel, chunks of zlib-compressed little-endian float32."""

import zlib

import numpy as np
from sqlmodel import Session, col, select

from backend.simulation.runner import COLUMNS
from backend.storage.errors import RunNotFound
from backend.storage.models import Run, RunSignalChunk

CHANNELS = COLUMNS
"""The stored channels, in the order of the simulator's signals and the CSV columns."""

SAMPLE_DTYPE = np.dtype("<f4")


def encode_chunk(values: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(values, dtype=SAMPLE_DTYPE).tobytes())


def decode_chunk(data: bytes) -> np.ndarray:
    return np.frombuffer(zlib.decompress(data), dtype=SAMPLE_DTYPE)


def read_signals(session: Session, run_id: int) -> dict[str, np.ndarray]:
    """Every flushed sample of the run: one float32 array per channel, keys in CHANNELS order.

    Raises RunNotFound if there is no such run.
    """
    if session.get(Run, run_id) is None:
        raise RunNotFound(run_id)
    chunks = session.exec(
        select(RunSignalChunk)
        .where(RunSignalChunk.run_id == run_id)
        .order_by(col(RunSignalChunk.channel), col(RunSignalChunk.seq))
    ).all()
    parts: dict[str, list[np.ndarray]] = {channel: [] for channel in CHANNELS}
    for chunk in chunks:
        parts[chunk.channel].append(decode_chunk(chunk.data))
    return {
        channel: np.concatenate(arrays) if arrays else np.empty(0, SAMPLE_DTYPE)
        for channel, arrays in parts.items()
    }
