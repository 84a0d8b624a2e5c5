"""The isolation host's wire format, shared by the parent (:mod:`.host`) and the child
(:mod:`.host_child`).

Both directions: a 4-byte little-endian payload length, a 1-byte code, the payload.
Requests: ``C`` a call (JSON ``{"m": method, "a": args}``), ``W`` a write of bound inputs
(no reply), ``S`` a step (two doubles ``t``, ``h``), ``R`` a read of bound outputs.
Replies: ``o`` a result, ``e`` an error (JSON), ``s`` a step that reached ``t + h`` (the
bound outputs follow), ``u`` a step outcome other than that (JSON).
"""

from __future__ import annotations

import struct

CALL, WRITE, STEP, READ = b"C", b"W", b"S", b"R"
OK, ERR, STEPPED, OUTCOME = b"o", b"e", b"s", b"u"
HEAD = struct.Struct("<Ic")
