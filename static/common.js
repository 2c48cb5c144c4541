/* Shared helpers for the pages: API calls with the one error shape, token, formatting. */
"use strict";

const Lane = (() => {
  const TOKEN_COOKIE = "lane_token";

  // What to tell a person for each API error code (the server's message is added).
  const ERROR_HINTS = {
    no_file: "Choose a video file first.",
    empty_file: "That file is empty.",
    bad_options: "The options were not accepted.",
    too_large: "That file is too large.",
    unsupported_media_type: "That file is not a video we can read. Is it an image, a sound file or damaged?",
    no_decodable_frames: "That video has no picture we can decode; it may be damaged or cut short.",
    too_long: "That video is too long.",
    queue_full: "The server is busy with other videos. Please try again in a minute.",
    queue_unavailable: "The job queue is not reachable right now. Please try again later.",
    unauthorized: "This server needs an API token.",
    job_not_found: "This job does not exist (any more).",
    not_ready: "The result is not ready yet.",
    network: "The server could not be reached. Check the connection and try again.",
  };

  class ApiError extends Error {
    constructor(status, code, message) {
      super(message);
      this.status = status;
      this.code = code;
    }
  }

  function errorFromResponse(status, text) {
    let code = "http_" + status;
    let message = "The server answered " + status + ".";
    try {
      const body = JSON.parse(text);
      if (body && body.error) {
        code = body.error.code || code;
        message = body.error.message || message;
      }
    } catch (_) {
      // not JSON (a proxy's error page, say): keep the generic message
    }
    if (status === 413 && code.startsWith("http_")) code = "too_large";
    return new ApiError(status, code, message);
  }

  async function api(url, options = {}) {
    let response;
    try {
      response = await fetch(url, { credentials: "same-origin", ...options });
    } catch (err) {
      throw new ApiError(0, "network", String(err));
    }
    if (response.status === 204) return null;
    const text = await response.text();
    if (!response.ok) throw errorFromResponse(response.status, text);
    return text ? JSON.parse(text) : null;
  }

  function explain(err) {
    const hint = ERROR_HINTS[err.code];
    if (!hint) return err.message || String(err);
    // the hint says it all for these; the server's wording would only repeat it
    const selfExplained = ["network", "unauthorized", "job_not_found"];
    return err.message && !selfExplained.includes(err.code) ? hint + " (" + err.message + ")" : hint;
  }

  function showError(err) {
    const box = document.getElementById("error-box");
    if (!box) return;
    if (!err) {
      box.hidden = true;
      box.textContent = "";
      return;
    }
    box.textContent = typeof err === "string" ? err : explain(err);
    box.hidden = false;
    if (err.code === "unauthorized") askToken();
  }

  function askToken() {
    const panel = document.getElementById("token-panel");
    if (!panel) return;
    panel.hidden = false;
    document.getElementById("token-input").focus();
  }

  function initTokenForm(onSaved) {
    const form = document.getElementById("token-form");
    if (!form) return;
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      const value = document.getElementById("token-input").value.trim();
      // Strict: the cookie is never sent by other sites' pages; path: only the API sees it
      document.cookie = TOKEN_COOKIE + "=" + encodeURIComponent(value) + "; path=/api; SameSite=Strict";
      document.getElementById("token-panel").hidden = true;
      showError(null);
      if (onSaved) onSaved();
    });
  }

  function formatBytes(n) {
    if (n == null) return "–";
    const units = ["bytes", "KiB", "MiB", "GiB"];
    let i = 0;
    while (n >= 1024 && i < units.length - 1) {
      n /= 1024;
      i += 1;
    }
    return (i === 0 ? n.toFixed(0) : n.toFixed(1)) + " " + units[i];
  }

  function formatSeconds(s) {
    if (s == null || !isFinite(s)) return "–";
    if (s < 60) return s.toFixed(s < 10 ? 1 : 0) + " s";
    const m = Math.floor(s / 60);
    const rest = Math.round(s - 60 * m);
    return rest === 0 ? m + " min" : m + " min " + String(rest).padStart(2, "0") + " s";
  }

  function formatDate(iso) {
    if (!iso) return "–";
    const d = new Date(iso);
    return d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
  }

  const STATUS_LABELS = { queued: "Queued", running: "Processing", done: "Done", failed: "Failed" };

  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [key, value] of Object.entries(attrs)) {
      if (key === "class") node.className = value;
      else if (key === "text") node.textContent = value;
      else node.setAttribute(key, value);
    }
    for (const child of children) node.append(child);
    return node;
  }

  return { api, ApiError, errorFromResponse, explain, showError, initTokenForm, formatBytes,
           formatSeconds, formatDate, STATUS_LABELS, el };
})();
