"""The registry of encoders: how a logic's disjunctions become rows, by name.

Adding an encoding is one new module with an
:class:`flightval.transcription.encoding.Encoder` plus an entry here (or a
call of :func:`register`); the transcription, the scenario and the command
line read the names from here.
"""

from __future__ import annotations

from flightval.errors import FlightvalError
from flightval.transcription.big_m import BIG_M
from flightval.transcription.encoding import Encoder
from flightval.transcription.hull import HULL

#: Every encoder, by name.
ENCODERS: dict[str, Encoder] = {encoder.name: encoder for encoder in (BIG_M, HULL)}
#: The shipped encodings' names (what a scenario's solver.encoding and --encoding accept).
ENCODINGS = tuple(ENCODERS)


def register(encoder: Encoder) -> Encoder:
    """Make ``encoder`` available to :func:`flightval.transcription.transcribe` by its name; returns it."""
    if encoder.name in ENCODERS and ENCODERS[encoder.name] is not encoder:
        raise FlightvalError(f"an encoder named '{encoder.name}' is already registered")
    ENCODERS[encoder.name] = encoder
    return encoder


def find_encoder(name: str) -> Encoder:
    """The encoder called ``name``.

    Raises
    ------
    FlightvalError
        Unknown name; the message lists the known ones.
    """
    if name not in ENCODERS:
        raise FlightvalError(f"unknown encoding '{name}' (known: {', '.join(ENCODERS)})")
    return ENCODERS[name]
