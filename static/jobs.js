/* The jobs list page: one page of /api/jobs at a time, refreshed while jobs are active. */
"use strict";

(() => {
  const API_JOBS = document.getElementById("main").dataset.api;
  const PER_PAGE = 20;
  const REFRESH_MS = 3000;     // while something is queued or running
  const body = document.querySelector("#jobs-table tbody");
  let page = 1;
  let timer = null;

  function statusCell(job) {
    let text = Lane.STATUS_LABELS[job.status] || job.status;
    if (job.status === "running") text += " " + Math.round(job.progress * 100) + " %";
    const cell = Lane.el("td", {}, Lane.el("span", { class: "badge " + job.status, text }));
    if (job.status === "failed" && job.error) cell.append(Lane.el("div", { class: "hint", text: job.error }));
    return cell;
  }

  function row(job) {
    const link = Lane.el("a", { href: job.links.page, text: job.input.filename || job.id });
    const remove = Lane.el("button", { type: "button", class: "small", text: "Delete" });
    remove.setAttribute("aria-label", "Delete " + (job.input.filename || job.id));
    remove.addEventListener("click", async () => {
      if (!window.confirm("Delete " + (job.input.filename || "this job") + " and its results?")) return;
      try {
        await Lane.api(API_JOBS + "/" + encodeURIComponent(job.id), { method: "DELETE" });
        load();
      } catch (err) {
        Lane.showError(err);
      }
    });
    const actions = Lane.el("td", { class: "actions" });
    if (job.status === "done") {
      actions.append(Lane.el("a", { href: job.links.download, class: "small button", text: "MP4" }), " ");
    }
    actions.append(remove);
    return Lane.el("tr", {},
      Lane.el("td", {}, link),
      statusCell(job),
      Lane.el("td", { class: "num", text: Lane.formatSeconds(job.input.duration) }),
      Lane.el("td", { text: Lane.formatDate(job.created_at) }),
      actions);
  }

  async function load() {
    clearTimeout(timer);
    try {
      const data = await Lane.api(API_JOBS + "?page=" + page + "&per_page=" + PER_PAGE);
      Lane.showError(null);
      body.replaceChildren(...data.jobs.map(row));
      document.getElementById("jobs-empty").hidden = data.total > 0;
      const pages = Math.max(1, Math.ceil(data.total / PER_PAGE));
      document.getElementById("page-info").textContent = "Page " + page + " of " + pages;
      document.getElementById("prev-page").disabled = page <= 1;
      document.getElementById("next-page").disabled = !data.links.next;
      if (data.jobs.some((j) => j.status === "queued" || j.status === "running")) {
        timer = setTimeout(load, REFRESH_MS);
      }
    } catch (err) {
      Lane.showError(err);
    }
  }

  document.getElementById("prev-page").addEventListener("click", () => { page -= 1; load(); });
  document.getElementById("next-page").addEventListener("click", () => { page += 1; load(); });
  Lane.initTokenForm(load);
  load();
})();
