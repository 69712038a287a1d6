"""The registry of encoders: how a logic's disjunctions become rows, by name.

Adding an encoding is one new module with an
:class:`flightval.transcription.encoding.Encoder` and a call of
:func:`register` (the shipped ones are registered here). The transcription,
a scenario's ``solver.encoding`` and the command line's ``--encoding`` ask
:data:`ENCODERS` for the names when they check one, so a registered encoder
is a choice everywhere.
"""

from __future__ import annotations

from flightval.registry import Registry
from flightval.transcription.big_m import BIG_M
from flightval.transcription.encoding import Encoder
from flightval.transcription.hull import HULL

#: Every encoder, by name (iterating it gives the names registered now).
ENCODERS: Registry[Encoder] = Registry("encoding", (BIG_M, HULL))


#: The registry's API under the names the transcription has always offered.
register, unregister, find_encoder = ENCODERS.register, ENCODERS.unregister, ENCODERS.find
