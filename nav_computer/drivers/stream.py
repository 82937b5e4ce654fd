"""What the two GNSS wire drivers share: a framer and the shared codec's decoder, time tags in
GPS seconds, and the rule for messages without a time of their own (1005, 1019, AID-HUI): they are
held and released just before the next timed message of the same wire, with its tag -- they belong
to the burst they arrive in; tagging them with the *previous* epoch would put them behind the
fusion horizon (late).  ``flush()`` releases what is held with the last tag."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

MAX_HELD = 256  # bounded: a stream of untimed messages cannot grow memory


class TaggedStreamDriver:
    def __init__(self, start_gps_s: float, framer, decoder):
        self.framer = framer
        self.decoder = decoder
        self._ref_s = float(start_gps_s)  # the last tag of this wire (first: the scenario start)
        self.chunks_received = 0
        self.by_type: Counter[str] = Counter()
        self._held: list[object] = []
        # called with every frame whose checksum is good, before it is decoded (the node's
        # RTCM forwarding to MAVLink); must not raise
        self.on_frame: Callable[[bytes], None] | None = None

    def _tag(self, m) -> float | None:
        """Measurement time of a decoded message in GPS seconds; None when it has none."""
        raise NotImplementedError

    def feed(self, chunk: bytes) -> list[tuple[float, object]]:
        """Bytes as they arrived -> [(measurement time, message)] in stream order."""
        self.chunks_received += 1
        out: list[tuple[float, object]] = []
        for fr in self.framer.feed(chunk):
            if self.on_frame is not None:
                self.on_frame(fr)
            m = self.decoder.feed(fr)
            if m is None:
                continue
            self.by_type[type(m).__name__] += 1
            t = self._tag(m)
            if t is None:
                if len(self._held) < MAX_HELD:
                    self._held.append(m)
                continue
            self._ref_s = max(self._ref_s, t)
            out.extend((t, h) for h in self._held)
            self._held.clear()
            out.append((t, m))
        return out

    def flush(self) -> list[tuple[float, object]]:
        out = [(self._ref_s, h) for h in self._held]
        self._held.clear()
        return out

    @property
    def rejected(self) -> Counter[str]:
        return self.framer.rejected + self.decoder.rejected

    def report(self) -> dict:
        rej = self.rejected
        return {
            "bytes_received": self.framer.bytes_in,
            "chunks_received": self.chunks_received,
            "frames_received": self.framer.frames + int(sum(self.framer.rejected.values())),
            "frames_accepted": int(self.decoder.accepted),
            "frames_rejected": int(sum(rej.values())),
            "rejected_by_reason": dict(sorted(rej.items())),
            "messages_by_type": dict(sorted(self.by_type.items())),
            "pending_bytes": self.framer.pending_bytes,
        }
