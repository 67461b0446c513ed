"""Numbered request/reply matching on a line transport.

Messages are `TALKER,VERB,SEQ[,ARG...]`. A request carries a sequence number 1..9999 that the
device echoes in its reply, so a reply that arrives after its request timed out is recognised
and dropped (counted as stale) instead of being taken for the answer to the next request.
Verbs listed as unsolicited (e.g. the arm's point stream) go to a callback instead.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

from drivers.errors import Disconnected, ProtocolError
from drivers.health import Health
from drivers.serial_line.codec import ErrorKind, FrameError

SEQ_MAX = 9999


class LineClient:
    """Request/reply layer of one device: lines go to `on_line`, errors to `on_frame_error`.

    send(payload) writes one payload; unsolicited(fields) receives stream messages. When
    `fail_on_corrupt` is set, a corrupt frame (one that started with `$`) fails the oldest
    pending request at once with ProtocolError: on a device that only answers, it was its reply.
    """

    def __init__(
        self,
        device: str,
        talker: str,
        send: Callable[[str], Awaitable[None]],
        health: Health,
        unsolicited_verbs: frozenset[str] = frozenset(),
        unsolicited: Callable[[list[str]], None] | None = None,
        fail_on_corrupt: bool = True,
    ) -> None:
        self.device = device
        self.talker = talker
        self._send = send
        self._health = health
        self._unsolicited_verbs = unsolicited_verbs
        self._unsolicited = unsolicited
        self._fail_on_corrupt = fail_on_corrupt
        self._seq = 0
        self._pending: dict[int, asyncio.Future[list[str]]] = {}

    def _next_seq(self) -> int:
        self._seq = self._seq % SEQ_MAX + 1
        return self._seq

    async def request(self, verb: str, *args: str) -> list[str]:
        """Send `TALKER,VERB,SEQ,args` and return the reply's fields (all of them).

        No timeout here: the caller wraps this in `DeviceDriver._exchange`. The reply may be the
        device's error message (verb `ER`); interpreting it is the caller's job.
        """
        seq = self._next_seq()
        future: asyncio.Future[list[str]] = asyncio.get_running_loop().create_future()
        self._pending[seq] = future
        try:
            try:
                await self._send(",".join([self.talker, verb, str(seq), *args]))
            except OSError as exc:
                raise Disconnected(self.device, f"write {verb}: {exc}") from exc
            return await future
        finally:
            self._pending.pop(seq, None)
            if future.done() and not future.cancelled():
                future.exception()  # failed while the write failed: already reported

    def on_line(self, payload: str) -> None:
        fields = payload.split(",")
        if len(fields) < 2 or fields[0] != self.talker:
            self._health.error("protocol_errors", f"unexpected line {payload!r}")
            return
        if fields[1] in self._unsolicited_verbs:
            if self._unsolicited is not None:
                self._unsolicited(fields)
            return
        if len(fields) < 3 or not fields[2].isdigit():
            self._health.error("protocol_errors", f"reply without sequence number: {payload!r}")
            return
        future = self._pending.get(int(fields[2]))
        if future is None or future.done():
            self._health.error("stale_data", f"reply to no pending request: {payload!r}")
            return
        future.set_result(fields)

    def on_frame_error(self, err: FrameError) -> None:
        counter = "checksum_errors" if err.is_checksum else "framing_errors"
        self._health.error(counter, f"{err.kind}: {err.raw!r}")
        if not self._fail_on_corrupt or err.kind is ErrorKind.GARBAGE:
            return
        for future in self._pending.values():
            if not future.done():
                future.set_exception(
                    ProtocolError(self.device, f"corrupt reply ({err.kind}): {err.raw!r}")
                )
                return

    def fail_all(self, reason: str) -> None:
        """Fail every pending request with Disconnected (the link is gone)."""
        for future in self._pending.values():
            if not future.done():
                future.set_exception(Disconnected(self.device, reason))
