/* Upload page and job page: choose or drop a file, upload with progress, follow the job,
   show the result (video, downloads, summary, chart). Data comes only from /api. */
"use strict";

(() => {
  const main = document.getElementById("main");
  const API_JOBS = main.dataset.api;              // /api/jobs
  const MAX_UPLOAD = Number(main.dataset.maxUpload);
  const MAX_DURATION = Number(main.dataset.maxDuration);
  const POLL_MS = 1000;                            // how often a running job is re-read

  const $ = (id) => document.getElementById(id);
  const panels = { upload: $("upload-panel"), status: $("status-panel"), result: $("result-panel") };
  const input = $("video-input");
  const dropZone = $("drop-zone");
  const button = $("upload-button");
  let chosen = null;          // the File to upload
  let currentJob = null;      // id of the job shown
  let pollTimer = null;
  let xhr = null;

  const DIRECTION_LABELS = {
    straight: "Straight ahead", slight_left: "Slight left curve", left: "Left curve",
    slight_right: "Slight right curve", right: "Right curve", unknown: "Unknown (no lane)",
  };

  function show(name) {
    for (const [key, panel] of Object.entries(panels)) panel.hidden = key !== name;
  }

  // --- choosing a file ---------------------------------------------------------------

  function choose(file) {
    Lane.showError(null);
    chosen = null;
    button.disabled = true;
    $("chosen-file").textContent = "";
    if (!file) return;
    if (file.size === 0) {
      Lane.showError("That file is empty.");
      return;
    }
    if (file.size > MAX_UPLOAD) {
      Lane.showError("That file is " + Lane.formatBytes(file.size) + "; the limit is " +
                     Lane.formatBytes(MAX_UPLOAD) + ".");
      return;
    }
    chosen = file;
    $("chosen-file").textContent = "Chosen: " + file.name + " (" + Lane.formatBytes(file.size) + ")";
    button.disabled = false;
  }

  input.addEventListener("change", () => choose(input.files[0]));
  dropZone.addEventListener("click", () => input.click());
  dropZone.addEventListener("keydown", (event) => {
    if (event.key === "Enter" || event.key === " ") {
      event.preventDefault();
      input.click();
    }
  });
  for (const type of ["dragenter", "dragover"]) {
    dropZone.addEventListener(type, (event) => {
      event.preventDefault();
      dropZone.classList.add("dragover");
    });
  }
  for (const type of ["dragleave", "drop"]) {
    dropZone.addEventListener(type, () => dropZone.classList.remove("dragover"));
  }
  dropZone.addEventListener("drop", (event) => {
    event.preventDefault();
    const files = event.dataTransfer && event.dataTransfer.files;
    if (!files || files.length === 0) return;
    if (files.length > 1) {
      Lane.showError("Drop one video at a time.");
      return;
    }
    choose(files[0]);
  });
  // a file dropped next to the zone must not make the browser navigate away from the page
  window.addEventListener("dragover", (event) => event.preventDefault());
  window.addEventListener("drop", (event) => event.preventDefault());

  // --- uploading ---------------------------------------------------------------------

  function setMeter(which, fraction, label) {
    const bar = $(which + "-progress");
    const pct = $(which + "-pct");
    if (fraction == null) {
      bar.removeAttribute("value");   // indeterminate
      pct.textContent = label || "…";
    } else {
      const value = Math.round(fraction * 100);
      bar.value = value;
      bar.textContent = value + " %";
      pct.textContent = label || value + " %";
    }
  }

  function options() {
    return JSON.stringify({ inset: $("opt-inset").checked, preset: $("opt-preset").value });
  }

  function upload(event) {
    event.preventDefault();
    if (!chosen) {
      Lane.showError("Choose a video file first.");
      return;
    }
    Lane.showError(null);
    show("status");
    $("status-title").textContent = "Uploading…";
    $("status-file").textContent = chosen.name;
    $("status-text").textContent = "Sending the video to the server.";
    setMeter("upload", 0);
    setMeter("process", 0, "waiting for the upload");

    const form = new FormData();
    form.append("video", chosen, chosen.name);
    form.append("options", options());
    xhr = new XMLHttpRequest();
    xhr.open("POST", API_JOBS);
    xhr.responseType = "text";
    xhr.upload.addEventListener("progress", (e) => {
      if (e.lengthComputable) setMeter("upload", e.loaded / e.total);
    });
    xhr.upload.addEventListener("load", () => {
      setMeter("upload", 1, "checking the file…");
      $("status-text").textContent = "Upload complete; the server is checking the file.";
    });
    xhr.addEventListener("load", () => {
      const request = xhr;
      xhr = null;
      if (request.status === 202) {
        const job = JSON.parse(request.responseText);
        setMeter("upload", 1, "done");
        history.pushState({ job: job.id }, "", job.links.page);
        follow(job);
      } else {
        failUpload(Lane.errorFromResponse(request.status, request.responseText));
      }
    });
    xhr.addEventListener("error", () => {
      xhr = null;
      failUpload(new Lane.ApiError(0, "network", ""));
    });
    xhr.addEventListener("abort", () => {
      xhr = null;
      show("upload");
    });
    xhr.send(form);
  }

  function failUpload(err) {
    show("upload");
    Lane.showError(err);
    $("error-box").focus();
  }

  $("upload-form").addEventListener("submit", upload);

  // --- following a job ---------------------------------------------------------------

  function follow(job) {
    currentJob = job.id;
    render(job);
  }

  async function poll() {
    pollTimer = null;
    if (!currentJob) return;
    try {
      render(await Lane.api(API_JOBS + "/" + encodeURIComponent(currentJob)));
    } catch (err) {
      if (err.code === "network") {
        $("status-text").textContent = "Lost contact with the server; retrying…";
        pollTimer = setTimeout(poll, POLL_MS * 3);
        return;
      }
      show("upload");
      Lane.showError(err);
    }
  }

  function render(job) {
    if (job.status === "done") {
      showResult(job);
      return;
    }
    if (job.status === "failed") {
      show("upload");
      Lane.showError("Processing " + (job.input.filename || "the video") + " failed: " +
                     (job.error || "unknown error") + ".");
      history.replaceState(null, "", "/");
      return;
    }
    show("status");
    $("status-file").textContent = job.input.filename || "";
    if ($("upload-progress").value < 100) setMeter("upload", 1, "done");
    if (job.status === "queued") {
      $("status-title").textContent = "Waiting for a worker…";
      $("status-text").textContent = "The video is queued; processing starts when a worker is free.";
      setMeter("process", 0, "queued");
    } else {
      $("status-title").textContent = "Processing…";
      const total = job.frames_total;
      $("status-text").textContent = total
        ? "Frame " + job.frames_done + " of about " + total + "."
        : "Frame " + job.frames_done + ".";
      setMeter("process", total ? job.progress : null);
    }
    pollTimer = setTimeout(poll, POLL_MS);
  }

  $("cancel-button").addEventListener("click", async () => {
    if (xhr) {
      xhr.abort();
      return;
    }
    if (!currentJob) return;
    const id = currentJob;
    currentJob = null;
    clearTimeout(pollTimer);
    try {
      await Lane.api(API_JOBS + "/" + encodeURIComponent(id), { method: "DELETE" });
      $("status-text").textContent = "Cancelled.";
    } catch (err) {
      Lane.showError(err);
    }
    history.replaceState(null, "", "/");
    show("upload");
  });

  // --- the result --------------------------------------------------------------------

  function fact(list, term, value) {
    list.append(Lane.el("dt", { text: term }), Lane.el("dd", { text: value }));
  }

  function showSummary(job) {
    const s = job.summary || {};
    const list = $("summary");
    list.replaceChildren();
    const frames = s.frames_total ?? job.frames_done;
    const byStatus = s.frames_by_status || {};
    fact(list, "Frames", String(frames));
    fact(list, "Both lines measured", (byStatus.measured ?? 0) + " frames");
    fact(list, "One line measured", (byStatus.partial ?? 0) + " frames");
    fact(list, "Predicted / lost", (byStatus.predicted ?? 0) + " / " + (byStatus.lost ?? 0) + " frames");
    fact(list, "Lane found", s.detection_rate == null ? "–" : Math.round(100 * s.detection_rate) + " % of frames");
    fact(list, "Video", (job.input.width || "?") + "×" + (job.input.height || "?") + ", " +
         Lane.formatSeconds(job.input.duration) + ", " + (job.input.fps ? job.input.fps.toFixed(2) + " fps" : "? fps"));
    if (s.processing) fact(list, "Processing time", Lane.formatSeconds(s.processing.seconds));
    for (const warning of s.warnings || []) fact(list, "Note", warning);

    const body = $("direction-table").querySelector("tbody");
    body.replaceChildren();
    const times = s.direction_time_s || {};
    const totalTime = Object.values(times).reduce((a, b) => a + b, 0);
    for (const [key, label] of Object.entries(DIRECTION_LABELS)) {
      const t = times[key] || 0;
      const share = totalTime > 0 ? Math.round((100 * t) / totalTime) + " %" : "–";
      body.append(Lane.el("tr", {}, Lane.el("th", { scope: "row", text: label }),
                          Lane.el("td", { class: "num", text: Lane.formatSeconds(t) }),
                          Lane.el("td", { class: "num", text: share })));
    }

    showEvents(s);
  }

  // Every event of the summary, in time order; choosing one seeks the player to its start.
  function showEvents(s) {
    const list = $("events");
    list.replaceChildren();
    const events = [];
    for (const ev of s.departure_events || []) events.push([ev, "Lane departure towards the " + ev.side + " line"]);
    for (const ev of s.collision_warning_events || []) events.push([ev, "Forward collision warning"]);
    for (const ev of s.following_events || []) events.push([ev, "Following too closely"]);
    events.sort((a, b) => a[0].start_s - b[0].start_s);
    if (events.length === 0) list.append(Lane.el("li", { text: "None: good lane keeping, no close following." }));
    for (const [ev, what] of events) {
      const button = Lane.el("button", {
        type: "button", class: "event", "data-start": String(ev.start_s),
        text: what + " at " + Lane.formatSeconds(ev.start_s) + " (until " + Lane.formatSeconds(ev.end_s) + ", " +
              Lane.formatSeconds(ev.duration_s) + ")",
      });
      button.addEventListener("click", () => {
        const video = $("result-video");
        video.currentTime = ev.start_s;
        video.focus();
      });
      list.append(Lane.el("li", {}, button));
    }
  }

  async function showResult(job) {
    currentJob = null;
    show("result");
    document.title = (job.input.filename || "Result") + " · Lane annotator";
    $("result-title").textContent = "Result: " + (job.input.filename || job.id);
    const video = $("result-video");
    if (video.getAttribute("src") !== job.links.video) video.src = job.links.video;
    $("dl-video").href = job.links.download;
    $("dl-json").href = job.links.telemetry + "?download=1";
    $("dl-csv").href = job.links.telemetry_csv + "&download=1";
    showSummary(job);
    try {
      const telemetry = await Lane.api(job.links.telemetry);
      LaneChart.draw($("chart"), telemetry.frames || [], $("chart-caption"));
    } catch (err) {
      $("chart-caption").textContent = "The telemetry could not be loaded: " + Lane.explain(err);
    }
  }

  // --- start -------------------------------------------------------------------------

  $("limit-size").textContent = Lane.formatBytes(MAX_UPLOAD);
  $("limit-duration").textContent = Lane.formatSeconds(MAX_DURATION);
  Lane.initTokenForm(() => {
    if (main.dataset.jobId) poll();
    else if (chosen) $("upload-form").requestSubmit();   // retry the upload the token stopped
  });
  window.addEventListener("popstate", () => window.location.reload());
  if (main.dataset.jobId) {
    currentJob = main.dataset.jobId;
    show("status");
    setMeter("upload", 1, "done");
    poll();
  }
})();
