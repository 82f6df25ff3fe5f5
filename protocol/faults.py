"""Fault injection on a link's outgoing frames: drop, duplicate, reorder, delay and corrupt.

Usable from tests and from every CLI, as a prefix of any link URL:

    faults(drop=0.05,dup=0.05,reorder=0.05,corrupt=0.01,delay=0.1,delay_ms=20,seed=1)+zenoh/vamex/1?role=sim

Each frame of a send is, in this order and with the given probabilities (seeded, so a run is
reproducible): dropped; corrupted (one byte after the header flipped, so its CRC fails at the
receiver); duplicated; held back and sent after the next send (reorder); or held back for
delay_ms (probability `delay`; sent with the first send after that). The link's own counters see what really went out; the
injector counts what it did in `faults_stats`.
"""
from __future__ import annotations

import random
import time
from dataclasses import dataclass

from protocol.frames import split_frames

_KEYS = {"drop", "dup", "reorder", "corrupt", "delay", "delay_ms", "seed"}


@dataclass(frozen=True)
class FaultConfig:
    drop: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    delay_ms: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for name in ("drop", "dup", "reorder", "corrupt", "delay"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"fault {name}={v!r}: a probability in [0, 1]")
        if not 0.0 <= self.delay_ms <= 10_000.0:
            raise ValueError(f"fault delay_ms={self.delay_ms!r}: 0..10000")

    @classmethod
    def parse(cls, spec: str) -> "FaultConfig":
        """'drop=0.05,dup=0.05' -> FaultConfig; unknown keys and bad numbers are errors."""
        vals: dict = {}
        for part in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = part.partition("=")
            if not sep or key not in _KEYS:
                raise ValueError(f"fault spec {spec!r}: expected key=value with key in {sorted(_KEYS)}")
            try:
                vals[key] = int(value) if key == "seed" else float(value)
            except ValueError:
                raise ValueError(f"fault spec {spec!r}: {key}={value!r} is not a number") from None
        return cls(**vals)


@dataclass
class FaultStats:
    frames: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    corrupted: int = 0


@dataclass
class _Held:
    due: float
    frame: bytes


class FaultInjector:
    """Wraps a link's transmit: faults are applied to each outgoing frame."""

    def __init__(self, link, cfg: FaultConfig):
        self.link = link
        self.cfg = cfg
        self.rng = random.Random(cfg.seed)
        self.stats = FaultStats()
        self._transmit = link._transmit
        self._next_send: list[bytes] = []          # reordered: go out after the next send
        self._held: list[_Held] = []               # delayed: go out once due
        link._transmit = self.transmit
        link.faults_stats = self.stats

    def transmit(self, data: bytes) -> bool:
        cfg, rng, st = self.cfg, self.rng, self.stats
        now = time.monotonic()
        out = []
        due = [h for h in self._held if h.due <= now]
        self._held = [h for h in self._held if h.due > now]
        late, self._next_send = self._next_send, []
        for frame in split_frames(data):
            st.frames += 1
            if rng.random() < cfg.drop:
                st.dropped += 1
                continue
            if cfg.corrupt and rng.random() < cfg.corrupt:
                i = rng.randrange(10, len(frame))   # past the MAVLink 2 header: the CRC fails
                frame = frame[:i] + bytes([frame[i] ^ 0xFF]) + frame[i + 1:]
                st.corrupted += 1
            copies = 2 if rng.random() < cfg.dup else 1
            st.duplicated += copies - 1
            for _ in range(copies):
                if rng.random() < cfg.reorder:
                    self._next_send.append(frame)
                    st.reordered += 1
                elif cfg.delay and rng.random() < cfg.delay:
                    self._held.append(_Held(now + cfg.delay_ms * 1e-3, frame))
                    st.delayed += 1
                else:
                    out.append(frame)
        frames = out + late + [h.frame for h in due]
        if not frames:
            return True
        return self._transmit(b"".join(frames))


def split_fault_prefix(url: str) -> tuple[FaultConfig | None, str]:
    """'faults(...)+URL' -> (FaultConfig, URL); any other URL -> (None, URL)."""
    if not url.startswith("faults("):
        return None, url
    close = url.find(")+")
    if close < 0:
        raise ValueError(f"{url!r}: expected faults(key=value,...)+URL")
    return FaultConfig.parse(url[len("faults("):close]), url[close + 2:]
