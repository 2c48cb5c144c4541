/* A small canvas chart of the telemetry: lateral offset (m), curve radius (m, log scale),
   distance to the vehicle ahead (m) and the car's own speed (km/h) against time, sharing
   the time axis; gaps where a value was not measured. No library: the machine is offline. */
"use strict";

const LaneChart = (() => {
  const RADIUS_MIN_M = 50;        // tighter than any road a dash-cam video shows
  const RADIUS_MAX_M = 10000;     // beyond this a road reads as straight; drawn on the top line
  const COLORS = { offset: "#1f5fbf", radius: "#b45309", distance: "#047857", speed: "#7c3aed",
                   grid: "#d4d8de", text: "#333", zero: "#777" };

  function niceStep(range, ticks) {
    const raw = range / ticks;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const f of [1, 2, 2.5, 5, 10]) if (raw <= f * mag) return f * mag;
    return 10 * mag;
  }

  function series(frames, value) {
    // thin long videos to about two points a pixel column; the shape survives
    const stride = Math.max(1, Math.ceil(frames.length / 2000));
    const out = [];
    for (let i = 0; i < frames.length; i += stride) out.push([frames[i].time_s, value(frames[i])]);
    return out;
  }

  function plotLine(ctx, points, x, y, color) {
    ctx.strokeStyle = color;
    ctx.lineWidth = 2;
    ctx.beginPath();
    let drawing = false;
    for (const [t, v] of points) {
      if (v == null || !isFinite(v)) {
        drawing = false;    // a gap where there was no lane
        continue;
      }
      if (drawing) ctx.lineTo(x(t), y(v));
      else ctx.moveTo(x(t), y(v));
      drawing = true;
    }
    ctx.stroke();
  }

  function panel(ctx, box, title, color) {
    ctx.strokeStyle = COLORS.grid;
    ctx.lineWidth = 1;
    ctx.strokeRect(box.left, box.top, box.width, box.height);
    ctx.fillStyle = color;
    ctx.font = "600 13px system-ui, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "bottom";
    ctx.fillText(title, box.left, box.top - 6);
  }

  function yTicks(ctx, box, values, y, label) {
    ctx.font = "12px system-ui, sans-serif";
    ctx.fillStyle = COLORS.text;
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (const v of values) {
      const py = y(v);
      ctx.strokeStyle = COLORS.grid;
      ctx.beginPath();
      ctx.moveTo(box.left, py);
      ctx.lineTo(box.left + box.width, py);
      ctx.stroke();
      ctx.fillText(label(v), box.left - 6, py);
    }
  }

  // a linear panel from 0 up to a round maximum (distance, speed)
  function linearPanel(ctx, box, frames, value, title, color, minMax) {
    const values = frames.map(value).filter((v) => v != null && isFinite(v));
    const step = niceStep(Math.max(minMax, ...values), 4);
    const vMax = Math.max(step, Math.ceil(Math.max(minMax, ...values) / step) * step);
    const y = (v) => box.top + ((vMax - Math.min(Math.max(v, 0), vMax)) / vMax) * box.height;
    panel(ctx, box, title, color);
    const ticks = [];
    for (let v = 0; v <= vMax + 1e-9; v += step) ticks.push(Number(v.toFixed(3)));
    yTicks(ctx, box, ticks, y, (v) => String(v));
    return y;
  }

  function describe(frames) {
    const offsets = frames.map((f) => f.offset_m).filter((v) => v != null);
    const radii = frames.filter((f) => f.radius_m != null);
    const lost = frames.filter((f) => !f.detected).length;
    if (offsets.length === 0) return "No lane was found in any of the " + frames.length + " frames, so there is nothing to plot.";
    const lo = Math.min(...offsets);
    const hi = Math.max(...offsets);
    const side = (v) => Math.abs(v).toFixed(2) + " m " + (v >= 0 ? "right" : "left");
    let text = "Offset from the lane centre ranged from " + side(lo) + " to " + side(hi) + ".";
    if (radii.length) {
      const tight = radii.reduce((a, b) => (b.radius_m < a.radius_m ? b : a));
      text += " Tightest curve: radius " + Math.round(tight.radius_m) + " m at " + tight.time_s.toFixed(1) + " s.";
    } else {
      text += " The road looked straight throughout.";
    }
    if (lost) text += " " + lost + " of " + frames.length + " frames had no lane (gaps).";
    const ahead = frames.filter((f) => f.vehicle_ahead);
    if (ahead.length) {
      const near = ahead.reduce((a, b) => (b.vehicle_ahead.distance_m < a.vehicle_ahead.distance_m ? b : a));
      text += " A vehicle ahead was seen on " + ahead.length + " frames, nearest " +
              near.vehicle_ahead.distance_m.toFixed(0) + " m at " + near.time_s.toFixed(1) + " s.";
    } else {
      text += " No vehicle ahead was seen.";
    }
    const speeds = frames.map((f) => f.speed_mps).filter((v) => v != null);
    if (speeds.length) {
      const mean = speeds.reduce((a, b) => a + b, 0) / speeds.length;
      text += " Speed measured on " + speeds.length + " frames, mean " + (3.6 * mean).toFixed(0) + " km/h.";
    }
    return text + " Positive offset: the car is right of the lane centre.";
  }

  function draw(canvas, frames, caption) {
    const render = () => {
      const ratio = window.devicePixelRatio || 1;
      const width = canvas.clientWidth || 600;
      const height = canvas.clientHeight || 320;
      canvas.width = Math.round(width * ratio);
      canvas.height = Math.round(height * ratio);
      const ctx = canvas.getContext("2d");
      ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
      ctx.clearRect(0, 0, width, height);

      const left = 64, right = 12, gap = 44;
      const plotH = (height - 24 - 3 * gap - 36) / 4;
      const box = (i) => ({ left, top: 24 + i * (plotH + gap), width: width - left - right, height: plotH });
      const top = box(0);
      const bottom = box(1);
      const third = box(2);
      const fourth = box(3);
      const tMax = frames.length ? Math.max(frames[frames.length - 1].time_s, 1e-3) : 1;
      const x = (t) => left + (t / tMax) * top.width;

      // offset: symmetric about zero, at least +-0.5 m so small wobbles do not look huge
      const offsets = frames.map((f) => f.offset_m).filter((v) => v != null && isFinite(v));
      const span = Math.max(0.5, ...offsets.map(Math.abs));
      const oStep = niceStep(2 * span, 4);
      const oMax = Math.ceil(span / oStep) * oStep;
      const yo = (v) => top.top + ((oMax - v) / (2 * oMax)) * top.height;
      panel(ctx, top, "Offset from lane centre (m, + = right)", COLORS.offset);
      const oTicks = [];
      for (let v = -oMax; v <= oMax + 1e-9; v += oStep) oTicks.push(Number(v.toFixed(3)));
      const decimals = oStep >= 1 ? 0 : oStep >= 0.1 && Number.isInteger(oStep * 10) ? 1 : 2;
      yTicks(ctx, top, oTicks, yo, (v) => (v > 0 ? "+" : "") + v.toFixed(decimals));
      ctx.strokeStyle = COLORS.zero;
      ctx.beginPath();
      ctx.moveTo(left, yo(0));
      ctx.lineTo(left + top.width, yo(0));
      ctx.stroke();
      plotLine(ctx, series(frames, (f) => f.offset_m), x, yo, COLORS.offset);

      // radius: log scale; straight road is drawn on the top line
      const logMin = Math.log10(RADIUS_MIN_M), logMax = Math.log10(RADIUS_MAX_M);
      const yr = (v) => {
        const c = Math.min(Math.max(v, RADIUS_MIN_M), RADIUS_MAX_M);
        return bottom.top + ((logMax - Math.log10(c)) / (logMax - logMin)) * bottom.height;
      };
      panel(ctx, bottom, "Curve radius (m, log scale; top line = straight)", COLORS.radius);
      yTicks(ctx, bottom, [100, 300, 1000, 3000, 10000], yr, (v) => (v >= 10000 ? "straight" : v >= 1000 ? v / 1000 + "k" : String(v)));
      plotLine(ctx, series(frames, (f) => (f.straight ? RADIUS_MAX_M : f.radius_m)), x, yr, COLORS.radius);

      // distance to the vehicle ahead (ego lane) and the car's own speed
      const dist = (f) => (f.vehicle_ahead ? f.vehicle_ahead.distance_m : null);
      const yd = linearPanel(ctx, third, frames, dist, "Distance to the vehicle ahead (m)", COLORS.distance, 20);
      plotLine(ctx, series(frames, dist), x, yd, COLORS.distance);
      const kmh = (f) => (f.speed_mps == null ? null : 3.6 * f.speed_mps);
      const ys = linearPanel(ctx, fourth, frames, kmh, "Speed (km/h, from the road's motion)", COLORS.speed, 50);
      plotLine(ctx, series(frames, kmh), x, ys, COLORS.speed);

      // shared time axis
      ctx.fillStyle = COLORS.text;
      ctx.font = "12px system-ui, sans-serif";
      ctx.textAlign = "center";
      ctx.textBaseline = "top";
      const tStep = niceStep(tMax, 6);
      for (let t = 0; t <= tMax + 1e-9; t += tStep) {
        for (const b of [top, bottom, third, fourth]) {
          ctx.strokeStyle = COLORS.grid;
          ctx.beginPath();
          ctx.moveTo(x(t), b.top);
          ctx.lineTo(x(t), b.top + b.height);
          ctx.stroke();
        }
        ctx.fillText(Number(t.toFixed(2)) + " s", x(t), fourth.top + fourth.height + 6);
      }
    };
    render();
    if (caption) caption.textContent = describe(frames);
    canvas.setAttribute("aria-label", describe(frames));
    canvas._laneRender = render;   // the observer always draws the latest data
    if (window.ResizeObserver && !canvas._laneObserved) {
      canvas._laneObserved = true;
      new ResizeObserver(() => canvas._laneRender()).observe(canvas);
    }
  }

  return { draw };
})();
