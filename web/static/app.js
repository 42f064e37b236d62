// TAM operator UI: drone status panel, link banner, login. Plain JS, no build step, no CDN.
// Two views share the drone cards code: the live one (WS /ws) and the replay one (fed by
// replay.js from WS /ws/replay/<session> with the same event shapes); one shows at a time.
"use strict";

// "<DiagnosticStatus name>.<KeyValue key>" of the agent's /tam/status (agent/live/status.py;
// tests/web/test_status_keys.py checks that the agent publishes every one of them).
const STATUS_KEYS = Object.freeze({
  laserRateHz: "laser.rate_hz",
  servoSpeedRadS: "servo.speed_rad_s",
  servoDeviationPct: "servo.speed_deviation_pct",
  fcRateHz: "fc.rate_hz",
  degenerateDirections: "odometry.degenerate_directions",
  residualM: "odometry.residual_rms_m",
  laserDropped: "laser.dropped",
  laserCorrupt: "laser.corrupt",
  cpuPercent: "system.cpu_percent",
  memoryMb: "system.rss_mb",
});

// Limits of the traffic lights: [green if within, amber if within, else red].
const LIMITS = Object.freeze({
  laserRateHz: { nominal: 40, greenFrac: 0.1, amberFrac: 0.25 },
  fcRateHz: { nominal: 100, greenFrac: 0.1, amberFrac: 0.3 },
  servoDeviationPct: { green: 5, amber: 10 },
  degenerateDirections: { green: 0, amber: 1 },
  residualM: { green: 0.03, amber: 0.08 },
  linkAgeS: { green: 1.0, amber: 2.0 },
  latencyMs: { green: 150, amber: 500 },
});
const SERVO_NOMINAL_RAD_S = Math.PI;
const RECONNECT_MIN_MS = 500;
const RECONNECT_MAX_MS = 10000;
const POLL_MS = 3000;
const TICK_MS = 250;
const EPOCH_2001_MS = 1e12; // anything earlier is not an epoch time

function makeView(containerId, live) {
  // drones: id -> {online, lastMsgMs, pose, status, card}; nowMs: the view's clock (replay time)
  return { drones: new Map(), containerId, live, nowMs: null };
}
const liveView = makeView("drones", true);
const replayView = makeView("replay-drones", false);
let mode = "live";
let socketUp = false;
let reconnectAtMs = 0;

// ---------------------------------------------------------------- status values
function flattenStatus(status) {
  // The server's status: {name: {level, message, values: {key: value}}} → {"name.key": value}.
  const flat = {};
  if (!status || typeof status !== "object") return flat;
  for (const [name, entry] of Object.entries(status)) {
    const values = entry && typeof entry === "object" ? entry.values : null;
    if (!values || typeof values !== "object") continue;
    for (const [key, value] of Object.entries(values)) flat[`${name}.${key}`] = value;
  }
  return flat;
}

function number(flat, name) {
  const v = flat[STATUS_KEYS[name]];
  if (v === undefined || v === null || v === "") return null;
  const x = Number(v);
  return Number.isFinite(x) ? x : null;
}

function rateLight(value, lim) {
  if (value === null) return "grey";
  const dev = Math.abs(value - lim.nominal) / lim.nominal;
  return dev <= lim.greenFrac ? "green" : dev <= lim.amberFrac ? "amber" : "red";
}

function bandLight(value, lim) {
  if (value === null) return "grey";
  const a = Math.abs(value);
  return a <= lim.green ? "green" : a <= lim.amber ? "amber" : "red";
}

function worst(...lights) {
  const order = ["red", "amber", "green", "grey"];
  const known = lights.filter((l) => l !== "grey");
  if (known.length === 0) return "grey";
  return order.find((l) => known.includes(l));
}

function fmt(value, digits, unit) {
  return value === null ? "—" : `${value.toFixed(digits)} ${unit}`;
}

// Epoch time from the API (seconds, ms or ns) → ms.
function epochMs(t) {
  if (t === null || t === undefined) return null;
  const x = Number(t);
  if (!Number.isFinite(x)) return null;
  if (x > 1e17) return x / 1e6; // ns
  if (x > 1e11) return x; // ms
  return x * 1000; // s
}

function lightRows(d, nowMs) {
  const flat = flattenStatus(d.status);
  const laser = number(flat, "laserRateHz");
  const fc = number(flat, "fcRateHz");
  const speed = number(flat, "servoSpeedRadS");
  let dev = number(flat, "servoDeviationPct");
  if (dev === null && speed !== null) {
    dev = (100 * (Math.abs(speed) - SERVO_NOMINAL_RAD_S)) / SERVO_NOMINAL_RAD_S;
  }
  const degenerate = number(flat, "degenerateDirections");
  const residual = number(flat, "residualM");
  const ageS = d.lastMsgMs === null ? null : (nowMs - d.lastMsgMs) / 1000;
  const poseMs = d.pose ? epochMs(d.pose.t) : null;
  const latency = d.latencyMs;
  const linkLight = !d.online ? "red" : ageS === null ? "grey" : bandLight(ageS, LIMITS.linkAgeS);
  return [
    ["laser", rateLight(laser, LIMITS.laserRateHz), fmt(laser, 1, "Hz")],
    [
      "servo",
      bandLight(dev, LIMITS.servoDeviationPct),
      speed === null && dev === null
        ? "—"
        : `${fmt(speed, 2, "rad/s")} (${dev === null ? "—" : dev.toFixed(1) + " %"})`,
    ],
    ["FC", rateLight(fc, LIMITS.fcRateHz), fmt(fc, 0, "Hz")],
    [
      "odometry",
      worst(
        bandLight(degenerate, LIMITS.degenerateDirections),
        bandLight(residual, LIMITS.residualM),
      ),
      `${degenerate === null ? "—" : degenerate} degenerate, ${fmt(residual, 3, "m")}`,
    ],
    ["link", linkLight, d.online ? `last ${ageS === null ? "—" : ageS.toFixed(1) + " s"}` : "lost"],
    [
      "latency",
      bandLight(latency, LIMITS.latencyMs),
      latency === null || poseMs === null ? "—" : `${latency.toFixed(0)} ms`,
    ],
  ];
}

function extraText(d) {
  const flat = flattenStatus(d.status);
  const parts = [];
  const dropped = number(flat, "laserDropped");
  const corrupt = number(flat, "laserCorrupt");
  const cpu = number(flat, "cpuPercent");
  const mem = number(flat, "memoryMb");
  if (dropped !== null || corrupt !== null) {
    parts.push(`scans dropped ${dropped ?? "—"} corrupt ${corrupt ?? "—"}`);
  }
  if (cpu !== null) parts.push(`CPU ${cpu.toFixed(0)} %`);
  if (mem !== null) parts.push(`mem ${mem.toFixed(0)} MB`);
  return parts.join(" · ");
}

// ---------------------------------------------------------------- drone cards
function drone(view, id) {
  let d = view.drones.get(id);
  if (!d) {
    const card = document.getElementById("drone-card").content.firstElementChild.cloneNode(true);
    card.dataset.drone = id;
    card.querySelector(".drone-id").textContent = id;
    document.getElementById(view.containerId).appendChild(card);
    d = { online: false, lastMsgMs: null, pose: null, status: {}, latencyMs: null, card };
    view.drones.set(id, d);
  }
  return d;
}

function applyRecord(view, rec) {
  if (!rec || typeof rec.id !== "string") return;
  const d = drone(view, rec.id);
  d.online = Boolean(rec.online);
  const seen = epochMs(rec.last_seen);
  if (seen !== null && seen > EPOCH_2001_MS) d.lastMsgMs = Math.max(d.lastMsgMs ?? 0, Math.min(seen, Date.now()));
  if (rec.pose) setPose(d, rec.pose, false);
  if (rec.status) d.status = rec.status;
}

// End-to-end latency: the pose's own stamp to its arrival at the server (the event's last_seen),
// so a busy browser does not count; without last_seen, to its arrival here.
function setPose(d, pose, live, serverSeen) {
  d.pose = pose;
  const poseMs = epochMs(pose.t);
  if (!live || poseMs === null) return;
  const seenMs = epochMs(serverSeen);
  d.latencyMs = (seenMs !== null && seenMs > EPOCH_2001_MS ? seenMs : Date.now()) - poseMs;
}

function renderCards(view, nowMs) {
  const lost = [];
  for (const [id, d] of view.drones) {
    const c = d.card;
    c.classList.toggle("offline", !d.online);
    c.querySelector(".online-state").textContent = d.online ? "online" : "offline";
    c.querySelector(".online-light").className = `light online-light light-${d.online ? "green" : "red"}`;
    c.querySelector(".age").textContent =
      d.lastMsgMs === null ? "" : `${((nowMs - d.lastMsgMs) / 1000).toFixed(1)} s ago`;
    const p = d.pose && d.pose.position;
    c.querySelector(".position").textContent = Array.isArray(p)
      ? `x ${p[0].toFixed(2)}  y ${p[1].toFixed(2)}  z ${p[2].toFixed(2)} m`
      : "position —";
    const body = c.querySelector(".lights tbody");
    body.replaceChildren(
      ...lightRows(d, nowMs).map(([name, light, text]) => {
        const tr = document.createElement("tr");
        tr.dataset.light = name;
        tr.innerHTML = `<td><span class="light light-${light}" title="${light}"></span></td><th></th><td class="mono"></td>`;
        tr.children[1].textContent = name;
        tr.children[2].textContent = text;
        return tr;
      }),
    );
    c.querySelector(".extra").textContent = extraText(d);
    if (!d.online) lost.push(id);
  }
  return lost;
}

function render(nowMs) {
  const lost = renderCards(liveView, nowMs);
  if (mode === "replay") renderCards(replayView, replayView.nowMs ?? nowMs);
  const shown = mode === "replay" ? replayView : liveView;
  document.getElementById("drones").classList.toggle("hidden", mode !== "live");
  document.getElementById("replay-drones").classList.toggle("hidden", mode !== "replay");
  document.getElementById("no-drones").classList.toggle("hidden", shown.drones.size > 0);
  const banner = document.getElementById("banner");
  let text = "";
  if (!socketUp) {
    const s = Math.max(0, (reconnectAtMs - nowMs) / 1000);
    text = `Connection to the ground station server lost — reconnecting${s > 0.05 ? ` in ${s.toFixed(1)} s` : "…"}`;
  } else if (lost.length) {
    text = `Link to drone ${lost.join(", ")} lost`;
  }
  banner.textContent = text;
  banner.classList.toggle("hidden", text === "");
  const pill = document.getElementById("server-link");
  pill.textContent = socketUp ? "server connected" : "server disconnected";
  pill.className = `pill pill-${socketUp ? "green" : "red"}`;
}

// ---------------------------------------------------------------- websocket
function handleEvent(view, ev) {
  if (Array.isArray(ev)) {
    ev.forEach((rec) => applyRecord(view, rec));
    return;
  }
  if (!ev || typeof ev !== "object") return;
  if (ev.type === "snapshot") {
    (ev.drones || []).forEach((rec) => applyRecord(view, rec));
    return;
  }
  if (typeof ev.drone !== "string") return;
  const d = drone(view, ev.drone);
  const seen = epochMs(ev.last_seen);
  d.lastMsgMs = seen !== null && seen > EPOCH_2001_MS ? Math.min(seen, Date.now()) : Date.now();
  switch (ev.type) {
    // online/offline come only from the server's link events and snapshots: a pose that was
    // waiting in the server's latest-wins slot may arrive just after the offline event.
    case "pose":
      setPose(d, ev.pose || ev, view.live, ev.last_seen);
      break;
    case "status":
      d.status = ev.status ?? ev.values ?? {};
      break;
    case "online":
      d.online = true;
      break;
    case "offline":
      d.online = false;
      break;
    default:
      break;
  }
}

function connect(attempt) {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
  const ws = new WebSocket(url);
  ws.onopen = () => {
    socketUp = true;
    attempt = 0;
  };
  ws.onmessage = (msg) => {
    try {
      handleEvent(liveView, JSON.parse(msg.data));
    } catch (err) {
      console.warn("bad event", err);
    }
  };
  ws.onclose = () => {
    socketUp = false;
    const delay = Math.min(RECONNECT_MAX_MS, RECONNECT_MIN_MS * 2 ** attempt);
    reconnectAtMs = Date.now() + delay;
    setTimeout(() => connect(attempt + 1), delay);
  };
}

async function poll() {
  try {
    const r = await fetch("/api/drones", { credentials: "same-origin" });
    if (r.ok) (await r.json()).forEach((rec) => applyRecord(liveView, rec));
  } catch (err) {
    // the websocket banner already says the server is unreachable
  }
}

// ---------------------------------------------------------------- login
async function showRole() {
  const el = document.getElementById("role");
  try {
    const r = await fetch("/api/me", { credentials: "same-origin" });
    const me = r.ok ? await r.json() : null;
    el.textContent = `role: ${me && me.role ? me.role : "none"}`;
    el.dataset.role = me && me.role ? me.role : "";
  } catch (err) {
    el.textContent = "role: ?";
  }
}

async function login(event) {
  event.preventDefault();
  const input = document.getElementById("password");
  const msg = document.getElementById("login-msg");
  try {
    const r = await fetch("/api/login", {
      method: "POST",
      credentials: "same-origin",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ password: input.value }),
    });
    if (r.ok) {
      msg.textContent = "";
      input.value = "";
    } else {
      const body = await r.json().catch(() => ({}));
      msg.textContent = body.detail || `login failed (${r.status})`;
    }
  } catch (err) {
    msg.textContent = "server unreachable";
  }
  showRole();
}

// ---------------------------------------------------------------- replay hook (replay.js)
function setMode(next) {
  mode = next === "replay" ? "replay" : "live";
  const pill = document.getElementById("mode");
  pill.textContent = mode;
  pill.className = `pill pill-${mode}`;
  if (mode === "live") {
    for (const d of replayView.drones.values()) d.card.remove();
    replayView.drones.clear();
    replayView.nowMs = null;
  }
  render(Date.now());
}

window.TAM = Object.freeze({
  handleReplayEvent: (ev) => handleEvent(replayView, ev),
  setReplayClock: (tS) => {
    replayView.nowMs = epochMs(tS);
  },
  setMode,
  epochMs,
});

document.getElementById("login").addEventListener("submit", login);
showRole();
poll();
connect(0);
setInterval(poll, POLL_MS);
setInterval(() => render(Date.now()), TICK_MS);
render(Date.now());
