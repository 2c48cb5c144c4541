"""Long videos split across workers: plan, one segment's run, the join.

A constant-rate video longer than ``SEGMENT_S`` becomes segments of about that length,
each a ``process_segment`` task any worker takes (``web.segstore`` holds their state).
A segment decodes ``SEGMENT_LEAD_S`` of video before its start that is tracked but not
written, so the tracker has settled at the seam, and writes its frames with the job's
encode settings and no audio, plus telemetry with the video's own frame indices.
The worker that finishes the last segment wins the job's lease (``claim_merge``) and
joins: ``lane.io.concat`` copies the H.264 streams one after the other (no re-encode),
muxes the source audio once and merges the telemetry; intermediates are then deleted.

A failed segment is retried alone (once); cancelling or deleting the job stops every
segment at its next heartbeat. A job that is run again (its joining worker died) joins
if all segments are done, else queues the unfinished ones again.
"""

from __future__ import annotations

import logging
import math
import secrets
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .jobrun import Beat, annotate_options, short
from .jobs import JobFolder, JobStatus
from .store import Job, JobStore
from .transfer import JobFiles, TransferError

log = logging.getLogger("lane.worker")

# A last segment shorter than this share of SEGMENT_S is folded into the one before.
MIN_LAST_SHARE = 0.5
# SEGMENT_S when unset and there is more than one worker to share the segments, s.
DEFAULT_SEGMENT_S = 120.0


def plan_bounds(frames: int, fps: float, segment_s: float) -> list[tuple[int, int | None]]:
    """Split ``frames`` into about ``segment_s`` long pieces: ``[(start, end)]``, the last end None."""
    size = max(1, round(segment_s * fps))
    count = max(1, math.floor(frames / size + (1 - MIN_LAST_SHARE)))
    size = math.ceil(frames / count)
    return [(i * size, (i + 1) * size if i < count - 1 else None) for i in range(count)]


def should_split(job: Job, settings: Mapping[str, Any]) -> bool:
    """Split constant-rate videos (known frame count) longer than ``SEGMENT_S``; 0 never splits."""
    meta, segment_s = job.input, segment_seconds(settings)
    if segment_s <= 0 or meta.get("variable_fps") is not False or not meta.get("frame_count"):
        return False
    return len(plan_bounds(_frames(job, settings), meta["fps"], segment_s)) > 1


def segment_seconds(settings: Mapping[str, Any]) -> float:
    """``SEGMENT_S``, or when unset: 120 s where other workers can share the segments (a Redis
    queue, several processes), 0 for the embedded single worker (splitting would only add work)."""
    value = settings.get("SEGMENT_S")
    if value is not None:
        return float(value)
    return DEFAULT_SEGMENT_S if settings.get("QUEUE") or settings.get("WORKERS", 1) > 1 else 0.0


def _frames(job: Job, settings: Mapping[str, Any]) -> int:
    meta = job.input
    return min(meta["frame_count"], int(settings["MAX_DURATION_S"] * meta["fps"]) + 1)


def advance(job: Job, lease: str, *, settings, store: JobStore, files: JobFiles,
            enqueue_segment: Callable[[str, int], None], on_gone) -> None:
    """A claimed split job: plan it, join it (all segments done), or queue what is unfinished."""
    if not job.segments:
        bounds = plan_bounds(_frames(job, settings), job.input["fps"], segment_seconds(settings))
        if store.plan_segments(job.id, lease, bounds):
            log.info("job %s: split into %d segments", job.id, len(bounds))
            for idx in range(len(bounds)):
                enqueue_segment(job.id, idx)
        return
    if all(s.status is JobStatus.DONE for s in store.segments(job.id)):
        merge(job, lease, settings=settings, store=store, files=files, on_gone=on_gone)
        return
    for idx in store.requeue_unfinished(job.id, lease):
        enqueue_segment(job.id, idx)


def run_segment(job_id: str, idx: int, *, settings: Mapping[str, Any], store: JobStore, files: JobFiles,
                enqueue_segment: Callable[[str, int], None], on_gone) -> None:
    """Annotate one segment; the worker finishing the last one joins them."""
    lease = secrets.token_hex(8)
    seg = store.claim_segment(job_id, idx, lease)
    job = store.get(job_id) if seg is not None else None
    if seg is None or job is None:
        log.info("job %s: segment %d not queued any more; skipped", job_id, idx)
        return
    log.info("job %s: segment %d started (frames %d..%s, attempt %d)", job_id, idx, seg.start_frame,
             seg.end_frame, seg.attempts)
    write = lambda done, total: store.beat_segment(job_id, idx, lease, frames_done=done)  # noqa: E731
    try:
        with Beat(store, write, settings["PROGRESS_INTERVAL_S"], f"{job_id[:8]}-{idx}") as beat:
            outcome = _annotate_segment(job, seg, settings=settings, files=files, beat=beat)
        if outcome is None:
            if store.get(job_id) is None:
                on_gone(job_id)
            return
        if not store.finish_segment(job_id, idx, lease, summary=outcome, frames_done=outcome["frames_total"]):
            log.info("job %s: segment %d finished but no longer ours", job_id, idx)
            return
    except KeyboardInterrupt:
        log.warning("job %s: segment %d interrupted by shutdown; queued again", job_id, idx)
        if store.release_segment(job_id, idx, lease):
            enqueue_segment(job_id, idx)
        raise
    except Exception as exc:  # this segment's run failed: it alone is tried again
        log.exception("job %s: segment %d failed", job_id, idx)
        reason = short(exc) if type(exc).__name__ == "VideoError" else f"processing failed: {short(exc)}"
        if store.fail_segment(job_id, idx, lease, reason) == "retry":
            enqueue_segment(job_id, idx)
        return
    merge_lease = secrets.token_hex(8)
    if store.claim_merge(job_id, merge_lease):
        merge(store.get(job_id), merge_lease, settings=settings, store=store, files=files, on_gone=on_gone)


def _annotate_segment(job: Job, seg, *, settings, files: JobFiles, beat: Beat) -> dict[str, Any] | None:
    """Run the pipeline over one segment; its summary, or None when cancelled."""
    from lane.annotate import Cancelled, FrameSpan, annotate_video
    from lane.io.video import VideoError

    video, telemetry = JobFolder.segment_names(seg.idx)
    frames = None if seg.end_frame is None else seg.end_frame - seg.start_frame
    with files.workspace(job.id) as work:
        kwargs = annotate_options(job, settings, files, work)
        src = files.fetch(job.id, JobFolder.INPUT, work)
        if src is None:
            raise VideoError("the uploaded video is gone")
        try:
            summary = annotate_video(src, work / video, telemetry_json=work / telemetry, progress=beat.update,
                                     should_cancel=beat.lost.is_set, **kwargs,
                                     span=FrameSpan(start_frame=seg.start_frame, frames=frames, audio=False,
                                                    lead_in=round(settings["SEGMENT_LEAD_S"] * job.input["fps"])))
        except Cancelled:
            log.info("job %s: segment %d stopped (deleted or failed elsewhere)", job.id, seg.idx)
            return None
        if frames is not None and summary["frames_total"] != frames:
            raise VideoError(f"segment {seg.idx} decoded {summary['frames_total']} of its {frames} frames")
        files.publish(job.id, video, work)
        files.publish(job.id, telemetry, work)
    return summary


def joined_extra(parts: list[dict[str, Any]], *, has_audio: bool) -> dict[str, Any]:
    """The summary fields the telemetry cannot know, for the whole video from its segments'."""
    first = parts[0]
    seconds = sum(p["processing"]["seconds"] for p in parts)
    frames = sum(p["frames_total"] for p in parts)
    warnings = [w for p in parts for w in p.get("warnings", []) if w not in first.get("warnings", [])]
    return {
        "input": first["input"],
        "output": {**first["output"], "frames": frames, "has_audio": has_audio},
        "processing": {**first["processing"], "seconds": round(seconds, 3),
                       "fps": round(frames / seconds, 2) if seconds else None, "segments": len(parts)},
        "warnings": list(dict.fromkeys(first.get("warnings", []) + warnings)),
    }


def merge(job: Job, lease: str, *, settings, store: JobStore, files: JobFiles, on_gone) -> None:
    """Join the done segments of ``job`` (held under ``lease``) into its results."""
    from lane.io.concat import join_telemetry, join_videos

    write = lambda done, total: store.heartbeat(job.id, lease)  # noqa: E731
    segs = store.segments(job.id)
    try:
        with Beat(store, write, settings["PROGRESS_INTERVAL_S"], f"{job.id[:8]}-join"), \
                files.workspace(job.id) as work:
            names = [JobFolder.segment_names(s.idx) for s in segs]
            videos = [_need(files.fetch(job.id, v, work), v) for v, _ in names]
            tele = [_need(files.fetch(job.id, t, work), t) for _, t in names]
            has_audio = bool(job.input.get("has_audio"))
            audio = files.fetch(job.id, JobFolder.INPUT, work) if has_audio else None
            out = JobFolder(work)
            join_videos(videos, out.video, audio_src=audio, audio_copy=job.input.get("audio_codec") == "aac")
            extra = joined_extra([s.summary for s in segs], has_audio=has_audio)
            summary = join_telemetry(tele, fps=float(extra["output"]["fps"]), json_path=out.telemetry_json,
                                     csv_path=out.telemetry_csv, extra=extra)
            for name in JobFolder.RESULTS:
                files.publish(job.id, name, work)
    except KeyboardInterrupt:
        if store.release(job.id, lease):
            log.warning("job %s: join interrupted by shutdown; queued again", job.id)
        raise
    except (TransferError, Exception) as exc:
        log.exception("job %s: joining the segments failed", job.id)
        store.fail(job.id, lease, f"joining the segments failed: {short(exc)}")
        return
    if not store.finish(job.id, lease, summary=summary, frames_done=summary["frames_total"]):
        if store.get(job.id) is None:
            on_gone(job.id)
        return
    for video, telemetry in names:
        files.discard(job.id, video)
        files.discard(job.id, telemetry)
    log.info("job %s: joined %d segments (%d frames)", job.id, len(segs), summary["frames_total"])


def _need(path: Path | None, name: str) -> Path:
    if path is None:
        raise FileNotFoundError(f"segment file {name} is missing")
    return path
