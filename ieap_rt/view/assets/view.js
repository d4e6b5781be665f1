// The live page of an ieap-rt run: polls api/data (state + the new min/max buckets) and draws them
// with uPlot. Every request carries the page's token; a lost connection is retried and the page
// picks up where it was (the buckets are numbered, so nothing is drawn twice or lost).
// What it costs the machine is bounded (docs/view.md, "The loop does not notice"): a plot is redrawn
// only when it has new points, the whole run's plots at most once a second, and a hidden page (a
// background tab, a phone's dark screen) neither polls nor draws until it is shown again.
(() => {
  "use strict";
  const token = new URLSearchParams(location.search).get("token") || "";
  const q = "token=" + encodeURIComponent(token);
  const $ = (id) => document.getElementById(id);
  const POS = [["ref_raw_mm", "reference (raw)", "#9e9e9e", [6, 4]], ["ref_mm", "reference (shaped)", "#212121"],
               ["laser_mm", "laser", "#d62728"], ["est_mm", "estimate", "#1f77b4"]];
  const CUR_UNITS = [["fA", 1e6], ["pA", 1e3], ["nA", 1], ["µA", 1e-3], ["mA", 1e-6], ["A", 1e-9]];

  const mk = () => ({ t: [], s: {}, end: -1 });
  let win = mk(), ov = mk(), runId = null, info = null, windowS = 5, charts = null, curUnit = ["nA", 1];
  let failures = 0, updates = 0, ended = false, stopSent = false, paused = false;
  // the whole run's plots: a bucket there is 1/1000 of the run, so once a second shows all there is to see
  const OVERVIEW_MS = 1000;
  let lastOverview = -Infinity, winNew = false, ovNew = false;
  const draws = { window: 0, overview: 0 };  // plots drawn (setData calls), for tests and the curious
  const onScreen = {}, stale = {};  // per plot: whether it is in sight (IntersectionObserver); has undrawn points
  // what a test (or a curious user in the console) can read
  window.ieapView = { get updates() { return updates; }, get windowPoints() { return win.t.length; },
                      get overviewPoints() { return ov.t.length; }, get lastT() { return win.t[win.t.length - 1]; },
                      get paused() { return paused; }, draws,
                      get outOfSight() { return Object.keys(onScreen).filter((k) => !onScreen[k]); }, lastState: null };

  // whether it brought points to draw
  function apply(store, part, keepS) {
    const fresh = part.reset || part.t.length > 0;
    if (part.reset) {
      store.t = part.t.slice();
      store.s = {};
      for (const k in part.series) store.s[k] = part.series[k].slice();
    } else {
      for (const v of part.t) store.t.push(v);
      for (const k in part.series) { const a = store.s[k] || (store.s[k] = []); for (const v of part.series[k]) a.push(v); }
    }
    store.end = part.end;
    if (keepS && store.t.length) {
      const lim = store.t[store.t.length - 1] - keepS;
      let i = 0;
      while (i < store.t.length && store.t[i] < lim) i++;
      if (i) { store.t.splice(0, i); for (const k in store.s) store.s[k].splice(0, i); }
    }
    return fresh;
  }

  function width(el) { return Math.max(240, el.clientWidth || 320); }
  function height() { return window.innerWidth < 600 ? 150 : 190; }

  function makeChart(el, title, series, yLabel, xRange) {
    const opts = {
      title, width: width(el), height: height(), legend: { live: true },
      scales: { x: { time: false, range: xRange } },
      axes: [{ label: "t [s]", size: 36 }, { label: yLabel, size: 60 }],
      series: [{ label: "t [s]", value: (u, v) => v == null ? "–" : v.toFixed(3) }].concat(series.map(
        ([, label, stroke, dash, spanGaps]) => ({ label, stroke, width: 1.4, dash, spanGaps: !!spanGaps,
                                       value: (u, v) => v == null ? "–" : v.toPrecision(4) }))),
    };
    return new uPlot(opts, [[]].concat(series.map(() => [])), el);
  }

  function buildCharts() {
    // the limits are lines of two points (first and last), not thousands of dashes to rasterize
    const uSeries = [["u_v", "voltage", "#2ca02c"], ["u_max", "+limit", "#c62828", [3, 3], true],
                     ["u_min", "−limit", "#c62828", [3, 3], true]];
    const iSeries = [["sensor", "sensor current", "#7b1fa2"]];
    const wRange = (u, lo, hi) => [Math.max(0, (hi || 0) - windowS), Math.max(windowS, hi || 0)];
    const oRange = () => [0, info.total_s];
    const c = {};
    for (const [p, range] of [["w", wRange], ["o", oRange]]) {
      c[p + "pos"] = makeChart($(p + "-pos"), "position", POS, "mm", range);
      c[p + "u"] = makeChart($(p + "-u"), "voltage", uSeries, "V", range);
      c[p + "i"] = makeChart($(p + "-i"), "sensor current", iSeries, curUnit[0], range);
    }
    new ResizeObserver(() => {
      for (const k in c) c[k].setSize({ width: width(c[k].root.parentElement), height: height() });
    }).observe(document.body);
    // a plot scrolled out of sight is not drawn; it catches up when it comes into sight
    const watch = new IntersectionObserver((entries) => {
      for (const e of entries) {
        const k = e.target.dataset.chart;
        onScreen[k] = e.isIntersecting;
        if (e.isIntersecting && stale[k]) setChart(c, k);
      }
    });
    for (const k in c) { c[k].root.parentElement.dataset.chart = k; watch.observe(c[k].root.parentElement); }
    return c;
  }

  function pickCurrentUnit() {
    let m = 0;
    for (const a of [win.s.sensor_na || [], ov.s.sensor_na || []]) for (const v of a) if (v != null && Math.abs(v) > m) m = Math.abs(v);
    if (m === 0) return curUnit;
    for (const u of CUR_UNITS) if (m * u[1] < 1000) return u;
    return CUR_UNITS[CUR_UNITS.length - 1];
  }

  function edges(n, v) {
    const a = new Array(n).fill(null);
    if (n && Number.isFinite(v)) { a[0] = v; a[n - 1] = v; }
    return a;
  }

  // the points of plot ``k`` ("wpos": the window's position, "ou": the whole run's voltage, ...)
  function dataOf(k) {
    const st = k[0] === "w" ? win : ov, s = st.s, n = st.t.length, what = k.slice(1), lim = info.u_max_v;
    if (what === "pos") return [st.t].concat(POS.map(([c]) => s[c] || []));
    if (what === "u") return [st.t, s.u_v || [], edges(n, lim), edges(n, -lim)];
    return [st.t, (s.sensor_na || []).map((v) => v == null ? null : v * curUnit[1])];
  }

  function setChart(c, k) {
    c[k].setData(dataOf(k));
    stale[k] = false;
    draws[k[0] === "w" ? "window" : "overview"]++;
  }

  // marks the plots that have new points: the window's at every poll, the whole run's at most every
  // OVERVIEW_MS (and once more when the run has ended); draws those on screen. ``now``: the page's clock [ms]
  function draw(now) {
    if (!charts) charts = buildCharts();
    const unit = pickCurrentUnit();
    if (unit[0] !== curUnit[0]) {
      curUnit = unit;
      winNew = ovNew = true;
      for (const k of ["wi", "oi"]) charts[k].axes[1].label = unit[0];
    }
    if (winNew) { for (const k of ["wpos", "wu", "wi"]) stale[k] = true; winNew = false; }
    if (ovNew && (ended || now - lastOverview >= OVERVIEW_MS)) {
      for (const k of ["opos", "ou", "oi"]) stale[k] = true;
      ovNew = false;
      lastOverview = now;
    }
    for (const k in charts) if (stale[k] && onScreen[k] !== false) setChart(charts, k);
  }

  function fmt(v, d, unit) { return v == null ? "–" : v.toFixed(d) + (unit ? " " + unit : ""); }

  function setStatus(text, cls) { const b = $("status"); b.textContent = text; b.className = "badge " + (cls || ""); }

  function show(d) {
    const st = d.state, inf = d.info;
    $("elapsed").textContent = `${fmt(st.t_s, 2)} / ${fmt(inf.total_s, 2)} s`;
    $("progress").value = inf.total_s > 0 ? Math.min(1, st.t_s / inf.total_s) : 0;
    const wd = $("watchdog");
    wd.textContent = st.watchdog_t_s != null ? `tripped at ${st.watchdog_t_s.toFixed(3)} s` : (st.guardian ? "guardian acted" : "ok");
    wd.className = "v " + (st.watchdog_t_s != null || st.guardian ? "bad" : "ok");
    const late = st.late != null ? st.late : st.late_seen;
    $("late").textContent = String(late) + (st.saturated ? ` · at limit ${st.saturated}` : "");
    $("rms").textContent = fmt(st.rms_err_mm, 4, "mm");
    $("rms-est").textContent = fmt(st.rms_est_err_mm, 4, "mm");
    $("peak-u").textContent = `${fmt(st.peak_u_v, 3)} / ${fmt(st.last_u_v, 3)} V`;
    const er = $("end-reason");
    ended = st.end_reason != null;
    er.textContent = ended ? st.end_reason : (st.unfinished ? "did not finish (its process is gone)" : (st.stopping ? "stopping: " + (st.stop_cause || "") : "running"));
    er.className = "v " + (!ended ? "" : st.end_reason === "completed" ? "ok"
      : (st.end_reason.startsWith("stopped") || st.end_reason.startsWith("interrupted")) ? "warn" : "bad");
    const safeStop = ended && (st.end_reason.startsWith("stopped") || st.end_reason.startsWith("interrupted"));
    if (ended) setStatus("ended: " + st.end_reason, st.end_reason === "completed" ? "ended" : safeStop ? "stopping" : "bad");
    else if (st.stopping) setStatus("stopping: ramping to 0 V", "stopping");
    else if (st.running) setStatus(st.catching_up ? "reading the run file…" : "running", "running");
    else if (st.unfinished) setStatus("not running (unfinished file)", "bad");
    else setStatus(st.catching_up ? "reading the run file…" : "waiting", "");
    if (ended && stopSent) $("message").textContent = "";
    const stop = $("stop");
    stop.hidden = d.readonly || ended || !(st.running || d.campaign);
    stop.disabled = stopSent || st.stopping;
    $("facts").textContent = [inf.material, inf.controller && inf.controller + " controller", inf.feedback && inf.feedback + " feedback",
      inf.rate_hz + " Hz", inf.plant, d.readonly ? "read-only (ieap-rt watch)" : ""].filter(Boolean).join(" · ");
    $("footer").textContent = (inf.run_file ? "run file " + inf.run_file : "no run file") +
      (st.gaps ? ` · ${st.gaps} samples not shown (the page's process fell behind)` : "") +
      (st.file_error ? " · " + st.file_error : "");
    $("window-title").textContent = `last ${windowS} s`;
    const camp = d.campaign;
    $("campaign").hidden = !camp;
    if (camp) {
      $("campaign-title").textContent = `${camp.kind} ${camp.name}: run ${camp.position} of ${camp.total}` +
        ` (${camp.finished} finished)` + (camp.state ? " · " + camp.state : "");
      const body = $("campaign-runs");
      body.textContent = "";
      camp.runs.forEach((r, i) => {
        const tr = document.createElement("tr");
        if (r.label === camp.current) tr.className = "current";
        for (const v of [i + 1, r.label, r.state, fmt(r.rms_err_mm, 4, "mm"), fmt(r.peak_u_v, 3, "V")]) {
          const td = document.createElement("td"); td.textContent = String(v); tr.appendChild(td);
        }
        body.appendChild(tr);
      });
    }
  }

  async function tick() {
    if (document.hidden) { paused = true; return; }  // polled again when shown (visibilitychange)
    let delay = 250;
    try {
      const r = await fetch(`api/data?${q}&w=${win.end}&o=${ov.end}`, { cache: "no-store" });
      if (r.status === 403) {
        setStatus("refused: " + (await r.text()).replace(/^403 forbidden: /, ""), "bad");
        delay = 5000;
      } else if (!r.ok) {
        throw new Error("HTTP " + r.status);
      } else {
        const d = await r.json();
        window.ieapView.lastState = d.state;
        if (d.run_id !== runId) { win = mk(); ov = mk(); runId = d.run_id; }
        info = d.info;
        windowS = d.window_s;
        winNew = apply(win, d.window, windowS) || winNew;
        ovNew = apply(ov, d.overview, 0) || ovNew;
        show(d);
        if (info) draw(performance.now());
        failures = 0;
        updates++;
        if (ended && !d.campaign) delay = 2000;
      }
    } catch (e) {
      failures++;
      setStatus(ended ? "the server has gone (the run ended); the page keeps what it showed" : "reconnecting…", ended ? "ended" : "stopping");
      delay = Math.min(5000, 500 * failures);
    }
    setTimeout(tick, delay);
  }

  $("stop").addEventListener("click", async () => {
    const b = $("stop");
    b.disabled = true;
    stopSent = true;
    $("message").textContent = "stop sent…";
    try {
      const r = await fetch(`api/stop?${q}`, { method: "POST", cache: "no-store" });
      const d = await r.json().catch(() => ({ message: "HTTP " + r.status }));
      $("message").textContent = (r.ok ? "" : "the stop did not reach the run: ") + d.message;
      if (!r.ok) { stopSent = false; b.disabled = false; }
    } catch (e) {
      $("message").textContent = "the stop did not reach the run (no connection): press again, or run `ieap-rt stop` on the lab PC";
      stopSent = false;
      b.disabled = false;
    }
  });

  document.addEventListener("visibilitychange", () => {
    if (!document.hidden && paused) { paused = false; tick(); }
  });

  tick();
})();
