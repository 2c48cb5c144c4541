"""Video in and out through ffmpeg subprocesses (the I/O edge of the package).

What a file is (``probe_video``, ``VideoInfo``, the frame-rate and rotation rules) is
``lane.io.probe``; its names are also importable from here.

Reading
    ``FrameReader`` runs one ffmpeg decoder piping raw frames and a reader thread that
    ``readinto``s them and fills a small pool of preallocated BGR buffers (no per-frame
    allocation, backpressure when the pool is empty). Even-sized video is piped as
    yuv420p and converted with OpenCV (half the pipe bytes, and OpenCV's SIMD
    conversion costs ~0.3 ms a 720p frame against ~1 ms in ffmpeg's swscale; on the
    encoder side ~0.4 ms against ~3.6 ms); odd sizes are piped as bgr24.

Writing
    ``FrameWriter`` runs one ffmpeg encoder: rawvideo from a pipe as input 0, the source
    file as input 1 for its audio (``-map 0:v -map 1:a?``), libx264 yuv420p
    ``+faststart`` into a temporary name that is renamed only after ffmpeg exited 0, so a
    failure never leaves a file that looks finished. yuv420p needs even sides: an odd
    width or height is padded by one black column/row at the right/bottom (every input
    pixel is kept; the output is at most one pixel larger). Pooled I420 frames go into the
    pipe without a copy on Linux (``vmsplice``: the pipe refers to the frame's pages) and
    are handed back once the encoder has read them.

Corrupt input
    Frames that decode are delivered; ffmpeg's error lines are kept as warnings. A read
    that stalls longer than ``stall_timeout_s`` kills the decoder and raises
    ``VideoError`` instead of hanging; a file with no decodable frame raises
    ``VideoError``.
"""

from __future__ import annotations

import array
import collections
import errno
import os
import queue
import select
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from .frames import BgrFrame
from .probe import (  # noqa: F401 (re-exported: callers import the video I/O from one place)
    MAX_VFR_RATE,
    VideoError,
    VideoInfo,
    clean_ffmpeg_line,
    count_frames,
    estimate_total,
    ffmpeg_exe,
    fps_fraction,
    input_options,
    parse_ffmpeg_info,
    probe_video,
)
from .yuv import I420Frame

# Frame buffers in flight between decoder, pipeline and encoder: enough to keep all
# three busy, small enough that memory stays flat (6 x 2.7 MB at 1280x720).
POOL_SIZE = 6
# The frame pool is one block the kernel may back with 2 MB pages (Linux transparent huge
# pages): reading a 720p frame from the decoder's pipe costs ~0.35 ms of CPU instead of
# ~0.8 ms with 4 kB pages (fewer page walks in the kernel's copy), and the pipeline and
# the encoder's splice walk the same pages.
_HUGE_PAGE = 2 << 20
# Largest pipe buffer Linux allows by default; fewer syscalls per 2.7 MB frame.
_PIPE_SIZE = 1 << 20
_F_SETPIPE_SZ = 1031


_MAX_WARNINGS = 20
# Up to this many pixels (1080p) one decoder thread is faster than the encoder anyway.
SINGLE_THREAD_DECODE_PX = 1920 * 1088


# A frame spliced into the encoder's pipe stays the pipe's until ffmpeg has read it: while
# the writer holds some, it looks this often (s) whether they were read, so a small frame
# pool is never starved by frames the encoder has long taken.
_HELD_POLL_S = 0.05


class EncoderError(RuntimeError):
    """The ffmpeg encoder failed (not the user's fault: disk full, bad build, ...)."""


class _Splicer:
    """Zero-copy writes of whole buffers into a pipe (Linux ``vmsplice``).

    The pipe refers to the buffer's pages instead of copying them (~0.25 ms of CPU a 720p
    frame), so a buffer must not change until the reading process has read it:
    ``consumed()`` says how many of the bytes sent so far it has read.
    """

    def __init__(self, fileobj):
        import ctypes
        import fcntl
        import termios

        class _Iovec(ctypes.Structure):
            _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]

        libc = ctypes.CDLL(None, use_errno=True)
        self._vmsplice = libc.vmsplice     # AttributeError where the C library has none
        self._vmsplice.argtypes = [ctypes.c_int, ctypes.POINTER(_Iovec), ctypes.c_ulong, ctypes.c_uint]
        self._vmsplice.restype = ctypes.c_ssize_t
        self._ctypes, self._iovec, self._ioctl, self._fionread = ctypes, _Iovec, fcntl.ioctl, termios.FIONREAD
        self._fd = fileobj.fileno()
        self.sent = 0
        self.consumed()                    # OSError where a pipe cannot tell its unread bytes

    @classmethod
    def open(cls, fileobj) -> _Splicer | None:
        """A splicer for ``fileobj``, or None where the platform has no vmsplice."""
        try:
            return cls(fileobj)
        except (ImportError, AttributeError, OSError):
            return None

    def send(self, data: np.ndarray) -> None:
        """Queue all of a C-contiguous array's bytes (blocks while the pipe is full)."""
        base, size, done = data.ctypes.data, data.nbytes, 0
        while done < size:
            n = self._vmsplice(self._fd, self._ctypes.byref(self._iovec(base + done, size - done)), 1, 0)
            if n < 0:
                err = self._ctypes.get_errno()
                if err == errno.EINTR:
                    continue
                raise OSError(err, os.strerror(err))
            done += n
        self.sent += size

    def consumed(self) -> int:
        """Bytes sent that the other end has read."""
        unread = array.array("i", [0])
        self._ioctl(self._fd, self._fionread, unread, True)
        return self.sent - unread[0]


def _grow_pipe(fileobj) -> None:
    """Enlarge a pipe's kernel buffer (Linux only; a no-op elsewhere)."""
    try:
        import fcntl

        fcntl.fcntl(fileobj.fileno(), _F_SETPIPE_SZ, _PIPE_SIZE)
    except (ImportError, OSError):
        pass  # not Linux, or the limit is lower: the default buffer still works


def frame_pool(count: int, shape: tuple[int, ...]) -> list[np.ndarray]:
    """``count`` uint8 buffers of ``shape``, side by side in one block that asks for huge
    pages (``madvise``); separate arrays where the platform has no such thing."""
    nbytes = int(np.prod(shape))
    try:
        import mmap

        block = mmap.mmap(-1, count * nbytes + _HUGE_PAGE)
        block.madvise(mmap.MADV_HUGEPAGE)
    except (ImportError, AttributeError, OSError, ValueError):
        return [np.empty(shape, np.uint8) for _ in range(count)]
    flat = np.frombuffer(block, np.uint8)
    skip = -flat.ctypes.data % _HUGE_PAGE     # start on a huge page: none is half used
    return [flat[skip + i * nbytes:skip + (i + 1) * nbytes].reshape(shape) for i in range(count)]


class _StderrTail(threading.Thread):
    """Drain a process's stderr (so it can never block on a full pipe), keep the tail."""

    def __init__(self, stream):
        super().__init__(daemon=True)
        self._stream = stream
        self.lines: collections.deque[str] = collections.deque(maxlen=_MAX_WARNINGS)

    def run(self) -> None:
        for raw in iter(self._stream.readline, b""):
            line = clean_ffmpeg_line(raw.decode("utf-8", "replace"))
            if line:
                self.lines.append(line)
        self._stream.close()


_EOF = object()


class FrameReader:
    """Decode a video into BGR (or I420) frames on a background thread.

    Iterating yields ``(index, frame)`` with ``frame`` an (H, W, 3) uint8 BGR array that
    is a view into a pooled buffer: hand it back with ``release(frame)`` (``FrameWriter``
    does that after writing it) or the reader stops once the pool is empty. With
    ``i420=True`` an even-sized video yields ``yuv.I420Frame`` objects instead: the
    decoder's own layout, with no colour conversion at all (odd sizes stay BGR).

    Parameters
    ----------
    path : str or PathLike
    info : VideoInfo
        From ``probe_video(path)``.
    max_duration_s : float, optional
        Stop after this much video time.
    stall_timeout_s : float
        Longest wait for one frame before the decoder is killed.
    pool_size : int
        Frame buffers shared by decoder, pipeline and encoder.
    i420 : bool
        Yield even-sized frames as ``I420Frame`` (no conversion); BGR arrays otherwise.
    start_frame : int
        First frame to decode (constant-rate input; the index yielded still counts from 0).
    max_frames : int, optional
        Stop after this many frames.
    """

    def __init__(self, path, info: VideoInfo, *, max_duration_s: float | None = None,
                 stall_timeout_s: float = 60.0, pool_size: int = POOL_SIZE, i420: bool = False,
                 start_frame: int = 0, max_frames: int | None = None):
        self.info = info
        # Even sizes come through the pipe as yuv420p (half the bytes) and are converted
        # by OpenCV, several times faster than ffmpeg's bgr24 conversion, or not at all
        # (i420); odd sizes (no I420 layout OpenCV accepts) come as bgr24.
        self.yuv = info.width % 2 == 0 and info.height % 2 == 0
        self.i420 = i420 and self.yuv
        self.frame_shape = (info.height * 3 // 2, info.width) if self.i420 else (info.height, info.width, 3)
        self.frame_bytes = info.width * info.height * 3 // (2 if self.yuv else 1)
        self.stall_timeout_s = stall_timeout_s
        cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error"]
        if info.width * info.height <= SINGLE_THREAD_DECODE_PX:
            # one decoder thread keeps up with the encoder and, on a machine the encoder
            # already fills, costs ~2 ms less CPU a 720p frame than frame threading
            cmd += ["-threads", "1"]
        if start_frame:
            # accurate input seek: decoding starts at the keyframe before and drops every
            # frame before this time, half a frame ahead of the wanted one (rounding-proof)
            cmd += ["-ss", f"{(start_frame - 0.5) / info.fps:.6f}"]
        cmd += [*input_options(info.container), "-i", str(path), "-map", "0:v:0", "-an", "-sn", "-dn"]
        if max_frames is not None:
            cmd += ["-frames:v", str(max_frames)]
        if info.variable_fps:
            cmd += ["-vf", f"fps={fps_fraction(info.fps)}"]
        else:
            cmd += ["-fps_mode", "passthrough"]
        if max_duration_s is not None:
            cmd += ["-t", f"{max_duration_s:.3f}"]
        cmd += ["-f", "rawvideo", "-pix_fmt", "yuv420p" if self.yuv else "bgr24", "pipe:1"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, bufsize=0)
        _grow_pipe(self._proc.stdout)
        self._stderr = _StderrTail(self._proc.stderr)
        self._stderr.start()
        self._free: queue.Queue = queue.Queue()
        self._pool = frame_pool(pool_size, self.frame_shape)
        # each buffer by its first byte's address: a view of one (any slice, any reshape)
        # is found by where its own first byte lies
        self._spans = sorted((buf.ctypes.data, buf.ctypes.data + buf.nbytes, buf) for buf in self._pool)
        for buf in self._pool:
            self._free.put(buf)
        self._ready: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self.frames_read = 0
        self.partial_tail = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="frame-reader")
        self._thread.start()

    def _run(self) -> None:
        stream = self._proc.stdout
        h, w = self.info.height, self.info.width
        convert = self.yuv and not self.i420
        yuv = np.empty((h * 3 // 2, w), np.uint8) if convert else None
        try:
            while not self._stop.is_set():
                try:
                    buf = self._free.get(timeout=0.5)
                except queue.Empty:
                    continue
                view = memoryview((yuv if convert else buf).reshape(-1))
                got = 0
                while got < self.frame_bytes:
                    n = stream.readinto(view[got:])
                    if not n:
                        break
                    got += n
                if got < self.frame_bytes:
                    self.partial_tail = got > 0
                    self._free.put(buf)
                    break
                if convert:
                    cv2.cvtColor(yuv, cv2.COLOR_YUV2BGR_I420, dst=buf)
                self._ready.put(I420Frame(buf) if self.i420 else buf)
                self.frames_read += 1
        except (OSError, ValueError) as exc:  # pipe closed under us by close()
            self._ready.put(exc)
        finally:
            self._ready.put(_EOF)

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        index = 0
        while True:
            try:
                item = self._ready.get(timeout=self.stall_timeout_s)
            except queue.Empty:
                self.close()
                raise VideoError(f"the decoder produced no frame for {self.stall_timeout_s:.0f} s; "
                                 "the file may be damaged") from None
            if item is _EOF:
                break
            if isinstance(item, Exception):
                raise VideoError(f"reading frames failed: {item}") from item
            yield index, item
            index += 1
        try:
            wait_exit(self._proc, self.stall_timeout_s)
        except subprocess.TimeoutExpired:
            self.close()  # its output ended but it does not exit: do not wait for it
        self._stderr.join(timeout=5)

    def release(self, frame) -> None:
        """Return a frame's buffer to the pool (any view of a pooled buffer works)."""
        data = frame.data if isinstance(frame, (I420Frame, BgrFrame)) else frame
        if not isinstance(data, np.ndarray) or data.size == 0:
            return
        at = data.ctypes.data
        for start, end, buf in self._spans:
            if start <= at < end:
                self._free.put(buf)
                return

    @property
    def returncode(self) -> int | None:
        return self._proc.poll()

    @property
    def warnings(self) -> list[str]:
        """ffmpeg's error lines (damaged packets, truncation) plus our own notes."""
        out = list(self._stderr.lines)
        if self.partial_tail:
            out.append("the last frame was incomplete and was dropped")
        rc = self._proc.poll()
        if rc not in (None, 0):
            out.append(f"the decoder exited with status {rc}")
        return out

    def close(self) -> None:
        """Stop decoding (idempotent); used on cancel and on errors."""
        self._stop.set()
        if self._proc.poll() is None:
            self._proc.kill()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass  # a process that ignores SIGKILL is the OS's problem; do not hang on it
        self._thread.join(timeout=5)
        if not self._thread.is_alive():
            self._proc.stdout.close()
        self._stderr.join(timeout=5)

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# libx264's presets, fastest first: anything else makes ffmpeg fail once the job runs.
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")


def wait_exit(proc: subprocess.Popen, timeout_s: float) -> int:
    """``proc.wait(timeout)`` without its polling: ``Popen.wait`` with a timeout sleeps in
    steps of up to 50 ms, which every job paid twice at its end. A pidfd wakes us the
    moment the process exits (Linux); elsewhere the plain wait is used.

    Raises
    ------
    subprocess.TimeoutExpired
    """
    if proc.returncode is not None:
        return proc.returncode
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):   # no pidfd here, or the process is already reaped
        return proc.wait(timeout=timeout_s)
    try:
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        if not poller.poll(max(0.0, timeout_s) * 1000.0):
            raise subprocess.TimeoutExpired(proc.args, timeout_s)
    finally:
        os.close(fd)
    return proc.wait()


def even_size(width: int, height: int) -> tuple[int, int]:
    """Return the output size for a frame size: odd sides grow by one pixel (padding)."""
    return width + (width % 2), height + (height % 2)


def encoder_command(dst: str, *, width: int, height: int, fps: float, preset: str = "veryfast",
                    audio_src: str | None = None, audio_copy: bool = False,
                    max_duration_s: float | None = None, crf: int | None = None,
                    sar: str = "1:1") -> list[str]:
    """Build the ffmpeg command that encodes rawvideo BGR from stdin into H.264 MP4.

    Parameters
    ----------
    dst : str
        Output file (written as MP4 whatever its extension).
    width, height : int
        Size of the frames, px. Even sizes are piped as yuv420p (converted by
        ``FrameWriter`` with OpenCV), odd sizes as bgr24 and padded to even by ffmpeg.
    fps : float
        Constant output rate.
    audio_src : str, optional
        File whose first audio stream is muxed in (re-encoded to AAC unless
        ``audio_copy``).
    sar : str
        Pixel aspect ratio "num:den" to tag the output with.
    """
    yuv = width % 2 == 0 and height % 2 == 0
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y",
           "-f", "rawvideo", "-pix_fmt", "yuv420p" if yuv else "bgr24", "-s", f"{width}x{height}",
           "-framerate", fps_fraction(fps), "-i", "pipe:0"]
    if audio_src is not None:
        if max_duration_s is not None:
            cmd += ["-t", f"{max_duration_s:.3f}"]
        cmd += [*input_options(), "-i", str(audio_src), "-map", "0:v:0", "-map", "1:a:0?"]
        cmd += ["-c:a", "copy"] if audio_copy else ["-c:a", "aac", "-b:a", "128k"]
    else:
        cmd += ["-map", "0:v:0"]
    filters = []
    if width % 2 or height % 2:
        ow, oh = even_size(width, height)
        filters.append(f"pad={ow}:{oh}:0:0:black")
    if sar != "1:1":
        filters.append(f"setsar={sar.replace(':', '/')}")
    if filters:
        cmd += ["-vf", ",".join(filters)]
    cmd += ["-c:v", "libx264", "-preset", preset, "-pix_fmt", "yuv420p"]
    if crf is not None:
        cmd += ["-crf", str(crf)]
    cmd += ["-movflags", "+faststart", "-f", "mp4", str(dst)]
    return cmd


class FrameWriter:
    """Encode BGR frames to H.264 MP4 with one ffmpeg process and a writer thread.

    ``write(frame)`` queues the frame (blocking when ``queue_size`` frames wait, at most
    ``stall_timeout_s``) and the thread pipes it to ffmpeg; ``on_written(frame)`` is called after each frame left the
    process (``FrameReader.release`` to recycle buffers). ``close()`` finishes the file
    and renames the temporary output to ``dst``; ``abort()`` discards it.
    """

    def __init__(self, dst, *, width: int, height: int, fps: float, preset: str = "veryfast",
                 audio_src=None, audio_copy: bool = False, max_duration_s: float | None = None,
                 on_written=None, queue_size: int = POOL_SIZE - 2, crf: int | None = None,
                 sar: str = "1:1", stall_timeout_s: float = 60.0):
        self.dst = Path(dst)
        self.tmp = self.dst.with_name(f".{self.dst.name}.part-{os.getpid()}-{threading.get_ident()}.mp4")
        self.yuv = width % 2 == 0 and height % 2 == 0
        self.frame_bytes = width * height * 3 // (2 if self.yuv else 1)
        self._shape = (height, width)
        self.frames_written = 0
        self.stall_timeout_s = stall_timeout_s
        self._on_written = on_written
        cmd = encoder_command(str(self.tmp), width=width, height=height, fps=fps, preset=preset,
                              audio_src=None if audio_src is None else str(audio_src),
                              audio_copy=audio_copy, max_duration_s=max_duration_s, crf=crf, sar=sar)
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, bufsize=0)
        _grow_pipe(self._proc.stdin)
        self._stderr = _StderrTail(self._proc.stderr)
        self._stderr.start()
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, queue_size))
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name="frame-writer")
        self._thread.start()

    def _run(self) -> None:
        stream = self._proc.stdin
        h, w = self._shape
        yuv = np.empty((h * 3 // 2, w), np.uint8) if self.yuv else None
        # only frames handed back through on_written are spliced: nothing else says when
        # their buffer may change again
        splicer = _Splicer.open(stream) if self._on_written is not None else None
        held: collections.deque = collections.deque()   # (bytes sent up to its end, frame)
        while True:
            try:
                frame = self._queue.get(timeout=_HELD_POLL_S if held else None)
            except queue.Empty:
                self._hand_back(held, splicer)
                continue
            if frame is None:
                break
            if self.error is None:
                try:
                    if splicer is not None and isinstance(frame, I420Frame):
                        splicer.send(frame.data)
                        held.append((splicer.sent, frame))
                        self.frames_written += 1
                        self._hand_back(held, splicer)
                        continue
                    if isinstance(frame, I420Frame):
                        view = memoryview(frame.data.reshape(-1))
                    elif self.yuv:
                        cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420, dst=yuv)
                        view = memoryview(yuv.reshape(-1))
                    else:
                        view = memoryview(np.ascontiguousarray(frame).reshape(-1))
                    sent = 0
                    while sent < self.frame_bytes:  # raw pipe writes may be partial
                        sent += stream.write(view[sent:])
                    self.frames_written += 1
                except (OSError, ValueError) as exc:  # encoder died: reported by close()
                    self.error = exc
            if self._on_written is not None:
                self._on_written(frame)
        self._drain(held, splicer)

    def _hand_back(self, held: collections.deque, splicer: _Splicer | None) -> None:
        """``on_written`` for the spliced frames the encoder has read (all, once it failed)."""
        read = None
        while held:
            if self.error is None and read is None:
                try:
                    read = splicer.consumed()
                except OSError as exc:   # the pipe is gone: nothing reads the frames any more
                    self.error = exc
            if self.error is None and held[0][0] > read:
                return
            self._on_written(held.popleft()[1])

    def _drain(self, held: collections.deque, splicer: _Splicer | None) -> None:
        """Wait until the encoder has read every spliced frame (or exited), handing them back."""
        deadline = time.monotonic() + self.stall_timeout_s
        while held:
            self._hand_back(held, splicer)
            if not held:
                break
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.error = self.error or EncoderError("the encoder stopped reading frames")
                continue
            time.sleep(0.002)

    def write(self, frame) -> None:
        """Queue one (H, W, 3) uint8 BGR frame (an array or a ``BgrFrame``) or an
        ``I420Frame`` of the writer's size; raises ``EncoderError`` once ffmpeg died."""
        if isinstance(frame, BgrFrame):
            frame = frame.data    # the pipe takes the array (and on_written hands it back)
        if isinstance(frame, I420Frame) and (frame.height, frame.width) != self._shape:
            raise ValueError(f"an I420 frame of {frame.width}x{frame.height} does not fit a "
                             f"{self._shape[1]}x{self._shape[0]} writer")
        if self.error is not None:
            raise EncoderError(self._failure("the encoder stopped accepting frames"))
        try:
            self._queue.put(frame, timeout=self.stall_timeout_s)
        except queue.Full:
            raise EncoderError(f"the encoder took no frame for {self.stall_timeout_s:.0f} s") from None

    def _failure(self, what: str) -> str:
        detail = "; ".join(self._stderr.lines) if self._stderr.lines else ""
        return f"{what}: {detail}" if detail else what

    def close(self, timeout_s: float = 600.0) -> Path:
        """Flush, wait for ffmpeg, check it, and move the file into place; return ``dst``."""
        self._queue.put(None)
        self._thread.join()
        try:
            self._proc.stdin.close()
        except OSError:
            pass  # already broken: the exit status below tells why
        try:
            rc = wait_exit(self._proc, timeout_s)
        except subprocess.TimeoutExpired:
            self.abort()
            raise EncoderError("the encoder did not finish in time") from None
        self._stderr.join(timeout=5)
        if rc != 0 or self.error is not None:
            self.abort()
            raise EncoderError(self._failure(f"the encoder failed (exit status {rc})"))
        if self.frames_written == 0 or not self.tmp.is_file() or self.tmp.stat().st_size == 0:
            self.abort()
            raise EncoderError("the encoder wrote no video")
        os.replace(self.tmp, self.dst)
        return self.dst

    def abort(self) -> None:
        """Kill the encoder and delete the partial output (idempotent)."""
        # the thread drops queued frames once error is set; killing ffmpeg unblocks a write
        self.error = self.error or EncoderError("aborted")
        if self._proc.poll() is None:
            self._proc.kill()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass  # see FrameReader.close
        if self._thread.is_alive():
            try:
                self._queue.put(None, timeout=5)
            except queue.Full:
                pass  # the thread is stuck on a dead pipe; it is a daemon, do not wait on it
            self._thread.join(timeout=5)
        try:
            self._proc.stdin.close()
        except OSError:
            pass  # broken pipe to a killed process: nothing left to flush
        self._stderr.join(timeout=5)
        try:
            self.tmp.unlink()
        except FileNotFoundError:
            pass

