"""BVH files: the joint hierarchy and the frames, parsed into numpy arrays.

Any hierarchy: ``ROOT`` / ``JOINT name { OFFSET x y z  CHANNELS n ... }`` nested to
any depth, ``End Site { OFFSET }`` leaves, then ``MOTION``, ``Frames: N``,
``Frame Time: dt`` and one line of N-channel floats per frame in hierarchy order.
The channel order is read from every CHANNELS line (it varies per file and per
joint); joints may have 0-6 channels, position channels replacing the OFFSET
components they name. LF, CRLF and CR line ends. Errors name the file and line.
"""
import os
import re
from dataclasses import dataclass
from typing import List, Tuple, Union

import numpy as np

from ..amass import BadSequence

_CHANNEL = re.compile(r"^([xyz])(position|rotation)$", re.IGNORECASE)
_FRAMES = re.compile(r"^frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^frame\s+time\s*:\s*(\S+)\s*$", re.IGNORECASE)


class BvhError(BadSequence):
    """A BVH file that cannot be used; the message names the file and the line."""


@dataclass
class Bvh:
    path: str
    names: List[str]                 # joints in file (topological) order; End Sites are not joints
    parents: np.ndarray              # (J,) int64, -1 for a root
    offsets: np.ndarray              # (J, 3) float64 OFFSET of each joint, file units
    channels: List[Tuple[str, ...]]  # per joint, e.g. ("Xposition", ..., "Zrotation"), as written
    end_parents: np.ndarray          # (E,) int64 joint of each End Site
    end_offsets: np.ndarray          # (E, 3) float64
    frame_time: float                # seconds
    motion: np.ndarray               # (N, C) float64, C = sum of the channel counts
    motion_line: int                 # line number of frame 0 (for messages)

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        return self.names.index(name)

    def columns(self) -> List[Tuple[int, int]]:
        """Per joint: (first column, count) of its channels in ``motion``."""
        out, c = [], 0
        for ch in self.channels:
            out.append((c, len(ch)))
            c += len(ch)
        return out


class _Tokens:
    """Whitespace tokens of the hierarchy with their line numbers."""

    def __init__(self, path, lines):
        self.path = path
        self.items = [(tok, i + 1) for i, line in enumerate(lines) for tok in line.split()]
        self.pos = 0
        self.last_line = self.items[-1][1] if self.items else 1

    def error(self, line, msg):
        return BvhError(f"{self.path}: line {line}: {msg}")

    def peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else (None, self.last_line)

    def take(self, what):
        if self.pos >= len(self.items):
            raise self.error(self.last_line, f"file ends inside the hierarchy (expected {what}; truncated?)")
        self.pos += 1
        return self.items[self.pos - 1]

    def expect(self, word):
        tok, line = self.take(repr(word))
        if tok.upper() != word.upper():
            raise self.error(line, f"expected {word!r}, found {tok!r}")
        return line

    def rest_of_line(self, line):
        out = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line:
            out.append(self.items[self.pos][0])
            self.pos += 1
        return out

    def number(self, what):
        tok, line = self.take(what)
        try:
            v = float(tok)
        except ValueError:
            raise self.error(line, f"{what}: expected a number, found {tok!r}") from None
        if not np.isfinite(v):
            raise self.error(line, f"{what}: expected a finite number, found {tok!r}")
        return v


def _split_lines(text):
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def _parse_hierarchy(tokens):
    names, parents, offsets, channels, ends = [], [], [], [], []
    tokens.expect("HIERARCHY")

    def joint(parent, keyword_line):
        name_tokens = tokens.rest_of_line(keyword_line)
        if name_tokens and name_tokens[-1] == "{":
            name_tokens.pop()
            tokens.pos -= 1  # leave the brace for expect below
        if not name_tokens:
            raise tokens.error(keyword_line, "joint without a name")
        name = " ".join(name_tokens)
        if name in names:
            raise tokens.error(keyword_line, f"joint name {name!r} appears twice")
        j = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append(())
        tokens.expect("{")
        while True:
            tok, line = tokens.take(f"OFFSET, CHANNELS, JOINT, End Site or '}}' in joint {name!r}")
            key = tok.upper()
            if key == "OFFSET":
                offsets[j] = [tokens.number(f"OFFSET of {name!r}") for _ in range(3)]
            elif key == "CHANNELS":
                tok, cl = tokens.take(f"channel count of {name!r}")
                if not re.fullmatch(r"\d+", tok) or int(tok) > 6:
                    raise tokens.error(cl, f"CHANNELS of {name!r}: expected a count 0-6, found {tok!r}")
                chans = []
                for _ in range(int(tok)):
                    c, cline = tokens.take(f"{tok} channel names of {name!r}")
                    if not _CHANNEL.match(c):
                        raise tokens.error(cline, f"CHANNELS of {name!r}: expected {tok} names like Xposition "
                                                  f"or Zrotation, found {c!r}")
                    chans.append(c)
                extra = tokens.rest_of_line(cl)
                if extra:
                    raise tokens.error(cl, f"CHANNELS of {name!r}: the count says {tok} but the line lists "
                                           f"{len(chans) + len(extra)} names")
                if len({c.lower() for c in chans}) != len(chans):
                    raise tokens.error(cl, f"CHANNELS of {name!r} names a channel twice: {chans}")
                channels[j] = tuple(chans)
            elif key == "JOINT":
                joint(j, line)
            elif key == "END":
                tokens.expect("Site")
                tokens.expect("{")
                tokens.expect("OFFSET")
                ends.append((j, [tokens.number(f"End Site OFFSET of {name!r}") for _ in range(3)]))
                tokens.expect("}")
            elif key == "}":
                break
            else:
                raise tokens.error(line, f"in joint {name!r}: expected OFFSET, CHANNELS, JOINT, End Site or "
                                         f"'}}', found {tok!r}")
        if offsets[j] is None:
            raise tokens.error(keyword_line, f"joint {name!r} has no OFFSET")

    while True:
        tok, line = tokens.peek()
        if tok is not None and tok.upper() == "ROOT":
            tokens.pos += 1
            joint(-1, line)
        elif not names:
            found = "the end of the file" if tok is None else repr(tok)
            raise tokens.error(line, f"expected ROOT after HIERARCHY, found {found}")
        else:
            break
    tokens.expect("MOTION")
    e_par = np.array([e[0] for e in ends], np.int64)
    e_off = np.array([e[1] for e in ends], np.float64).reshape(-1, 3)
    return names, np.array(parents, np.int64), np.array(offsets, np.float64), channels, e_par, e_off


def _motion_header(path, lines, start):
    """(frames, frame time, index of the first frame line) from the two lines after MOTION."""
    i = start
    values = []
    for pattern, what in ((_FRAMES, "'Frames: N'"), (_FRAME_TIME, "'Frame Time: seconds'")):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise BvhError(f"{path}: line {len(lines)}: file ends before {what} (truncated?)")
        m = pattern.match(lines[i].strip())
        if not m:
            raise BvhError(f"{path}: line {i + 1}: expected {what}, found {lines[i].strip()[:60]!r}")
        values.append((m.group(1), i + 1))
        i += 1
    (n_text, n_line), (dt_text, dt_line) = values
    if not re.fullmatch(r"\d+", n_text):
        raise BvhError(f"{path}: line {n_line}: Frames: expected a whole number, found {n_text!r}")
    if int(n_text) == 0:
        raise BvhError(f"{path}: line {n_line}: no frames ('Frames: 0')")
    try:
        dt = float(dt_text)
    except ValueError:
        raise BvhError(f"{path}: line {dt_line}: Frame Time: expected seconds, found {dt_text!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise BvhError(f"{path}: line {dt_line}: Frame Time must be a positive number of seconds, found {dt_text}")
    return int(n_text), dt, i


def _frames(path, lines, first, n, width):
    """(n, width) float64 from the frame lines starting at index ``first``; errors name the line."""
    rows = [i for i in range(first, len(lines)) if lines[i].strip()]
    if len(rows) < n:
        last = rows[-1] + 1 if rows else first
        raise BvhError(f"{path}: line {last}: file ends after {len(rows)} of {n} frames (truncated?)")
    if len(rows) > n:
        raise BvhError(f"{path}: line {rows[n] + 1}: more frame lines than 'Frames: {n}'")
    text = [lines[i] for i in rows]
    try:
        data = np.loadtxt(text, dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        data = None
    if data is None or data.shape != (n, width):
        for k, i in enumerate(rows):  # the slow path only runs to explain an error
            vals = lines[i].split()
            if len(vals) != width:
                cut = " (truncated?)" if k == n - 1 and len(vals) < width else ""
                raise BvhError(f"{path}: line {i + 1}: frame {k} has {len(vals)} values, the hierarchy's "
                               f"channels need {width}{cut}")
            for v in vals:
                try:
                    float(v)
                except ValueError:
                    raise BvhError(f"{path}: line {i + 1}: frame {k}: expected a number, found {v!r}") from None
        raise BvhError(f"{path}: line {rows[0] + 1}: frames could not be read as numbers")
    bad = ~np.isfinite(data)
    if bad.any():
        k = int(np.nonzero(bad.any(axis=1))[0][0])
        raise BvhError(f"{path}: line {rows[k] + 1}: frame {k} contains NaN or inf")
    return data, rows[0] + 1


def read_bvh(path: Union[str, os.PathLike]) -> Bvh:
    """Parse a BVH file. Returns ``Bvh``; raises ``BvhError`` naming the file and line."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e.strerror})") from None
    text = raw.decode("utf-8", "replace").lstrip("\ufeff")
    if not text.strip():
        raise BvhError(f"{path}: line 1: empty file (expected HIERARCHY)")
    lines = _split_lines(text)
    m = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    tokens = _Tokens(path, lines if m is None else lines[:m + 1])
    names, parents, offsets, channels, e_par, e_off = _parse_hierarchy(tokens)
    n, dt, first = _motion_header(path, lines, m + 1)
    width = sum(len(c) for c in channels)
    if width == 0:
        raise BvhError(f"{path}: line {m + 1}: the hierarchy has no channels, so the frames hold no motion")
    data, first_line = _frames(path, lines, first, n, width)
    return Bvh(path, names, parents, offsets, channels, e_par, e_off, dt, data, first_line)
