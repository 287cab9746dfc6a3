"""A run's signals as stored: per channel, chunks of zlib-compressed little-endian float32."""

import zlib

import numpy as np
from sqlmodel import Session, col, select

from backend.control.twin import PREDICTED_FIELDS
from backend.simulation.runner import COLUMNS
from backend.storage.errors import RunNotFound
from backend.storage.models import Run, RunSignalChunk

CHANNELS = COLUMNS
"""The stored channels every run has, in the order of the simulator's signals and the CSV
columns."""
EXTRA_CHANNELS = PREDICTED_FIELDS
"""Channels a run may have besides: the digital twin's predictions (NaN where it had none),
after CHANNELS in the signal JSON and the CSV columns."""

SAMPLE_DTYPE = np.dtype("<f4")


def encode_chunk(values: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(values, dtype=SAMPLE_DTYPE).tobytes())


def decode_chunk(data: bytes) -> np.ndarray:
    return np.frombuffer(zlib.decompress(data), dtype=SAMPLE_DTYPE)


def read_signals(session: Session, run_id: int) -> dict[str, np.ndarray]:
    """Every flushed sample of the run: one float32 array per channel, keys in CHANNELS
    order, then the EXTRA_CHANNELS the run has (a run recorded without them has none).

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
    extras = {chunk.channel for chunk in chunks} - set(CHANNELS)
    parts.update({channel: [] for channel in EXTRA_CHANNELS if channel in extras})
    for chunk in chunks:
        if chunk.channel in parts:
            parts[chunk.channel].append(decode_chunk(chunk.data))
    return {
        channel: np.concatenate(arrays) if arrays else np.empty(0, SAMPLE_DTYPE)
        for channel, arrays in parts.items()
    }
