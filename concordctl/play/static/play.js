// The browser side of `concordctl play serve`: it draws the state the server sends and sends keys.
// The server steps the engine; nothing here decides what happens in the kitchen.
"use strict";

const TILE = 80;
const KEYS = { ArrowUp: "north", ArrowDown: "south", ArrowRight: "east", ArrowLeft: "west", " ": "interact",
               Spacebar: "interact" };
const CHEF_COLOURS = ["#2f63c9", "#23894a"];
const $ = (id) => document.getElementById(id);

let config = null, socket = null, seat = null, grid = null, tickRate = 6;
let lastState = null, lastMsg = null;

function participant() {
  try { return localStorage.getItem("concordctl-participant") || undefined; } catch (e) { return undefined; }
}
function rememberParticipant(p) {
  try { localStorage.setItem("concordctl-participant", p); } catch (e) { /* private mode */ }
}

async function start() {
  config = await (await fetch("/api/config")).json();
  grid = config.grid;
  tickRate = config.tick_rate;
  $("layout-name").textContent = "- " + config.layout;
  const box = $("partners");
  for (const p of config.partners) {
    const b = document.createElement("button");
    b.className = "partner";
    b.dataset.id = p.id;
    b.textContent = p.kind === "human" ? "Play with another person" : "Play with " + p.label;
    b.onclick = () => join(p.id);
    box.appendChild(b);
  }
  const kitchen = $("kitchen");
  kitchen.width = config.width * TILE;
  kitchen.height = config.height * TILE;
  if (config.study) {  // a study: no free choice of partner; the server says what comes next
    $("lobby").hidden = true;
    $("study").hidden = false;
    $("study-text").textContent = "Welcome to the study " + config.study.name + ". You will play " +
      config.study.partners + " partners, " + config.study.games_per_partner +
      " game(s) each, and say which you preferred.";
    $("study-go").onclick = () => studyStep("/api/study/next", {});
    return;
  }
  const wanted = new URLSearchParams(location.search).get("partner");
  if (wanted) join(wanted);
}

async function studyStep(path, body) {
  const reply = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify(Object.assign({ participant: participant() }, body)) });
  const step = await reply.json();
  if (!reply.ok) { $("study-text").textContent = step.error || "error"; return; }
  rememberParticipant(step.participant);
  $("lobby").hidden = true; $("game").hidden = true; $("study").hidden = false; $("question").hidden = true;
  document.body.dataset.study = step.step;
  const go = $("study-go");
  go.hidden = false;
  if (step.step === "game") {
    $("study-text").textContent = "Game " + step.game + " of " + step.of + ": you play with " + step.label + ".";
    go.textContent = "Play";
    go.onclick = () => join("study");
  } else if (step.step === "question") {
    $("study-text").textContent = "";
    $("question").hidden = false;
    $("q-previous").textContent = step.previous;
    $("q-current").textContent = step.current;
    $("q-rated").textContent = step.current;
    $("rating-box").hidden = !step.rating;
    const box = $("ratings");
    box.textContent = "";
    for (let r = 1; r <= 5; r++) {
      const l = document.createElement("label");
      l.innerHTML = '<input type="radio" name="rating" value="' + r + '"> ' + r + " ";
      box.appendChild(l);
    }
    for (const el of document.querySelectorAll('input[name="preferred"]')) el.checked = false;
    go.textContent = "Next";
    go.onclick = () => {
      const pref = document.querySelector('input[name="preferred"]:checked');
      if (!pref) { $("study-text").textContent = "Please choose one of the two partners."; return; }
      const rated = document.querySelector('input[name="rating"]:checked');
      studyStep("/api/study/answer", { preferred: pref.value, rating: rated ? Number(rated.value) : null });
    };
  } else {
    $("study-text").textContent = "Thank you: the study is complete (" + step.games + " games).";
    go.hidden = true;
  }
}

async function join(partnerId) {
  const reply = await fetch("/api/join", { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ partner: partnerId, participant: participant() }) });
  const info = await reply.json();
  if (!reply.ok) { $("status").textContent = info.error || "could not join"; return; }
  rememberParticipant(info.participant);
  play(info.game, info.token, info.seat, info.partner);
}

// `token` is the seat's secret; without it (e.g. a shared game link) the server refuses the socket.
function play(gameId, token, mySeat, partner) {
  seat = mySeat;
  document.body.dataset.game = gameId;
  $("lobby").hidden = true;
  $("game").hidden = false;
  $("final").hidden = true;
  document.body.dataset.phase = "connecting";
  $("you").textContent = (seat === 0 ? "blue" : "green") + " chef";
  $("you").className = "seat" + seat;
  $("partner-name").textContent = partner ? partner.label : "";
  const proto = location.protocol === "https:" ? "wss://" : "ws://";
  socket = new WebSocket(proto + location.host + "/ws/" + encodeURIComponent(gameId));
  socket.onopen = () => socket.send(JSON.stringify({ token: token || "" }));
  socket.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  socket.onclose = (ev) => {
    if (document.body.dataset.phase !== "ended") {
      document.body.dataset.phase = "closed";
      $("status").textContent = ev.code === 4403 ? "This game is not yours to play." : "Disconnected.";
    }
  };
  $("kitchen").focus();
}

function onMessage(msg) {
  lastMsg = msg;
  if (msg.state) { lastState = msg.state; draw(msg.state); }
  $("score").textContent = msg.score;
  $("time-left").textContent = msg.time_left + " (" + Math.ceil(msg.time_left / tickRate) + " s)";
  if (msg.state) $("orders").textContent = orderText(msg.state.all_orders);
  if (msg.type === "hello" || msg.type === "waiting") {
    document.body.dataset.phase = "waiting";
    $("status").textContent = "Waiting for your partner...";
  } else if (msg.type === "start" || msg.type === "state") {
    document.body.dataset.phase = "running";
    $("status").textContent = "Arrow keys: move. Space: pick up / put down / serve.";
    document.dispatchEvent(new CustomEvent("game-tick", { detail: msg }));  // for scripted key presses
  } else if (msg.type === "end") {
    document.body.dataset.phase = "ended";
    $("status").textContent = msg.complete ? "Time is up." : "The game ended early (" + msg.reason + ").";
    $("final-score").textContent = msg.score;
    $("final-note").textContent = msg.complete ? "" : "(ended early)";
    $("final").hidden = false;
    if (config.study) $("again").textContent = "Continue";
    document.dispatchEvent(new CustomEvent("game-ended", { detail: msg }));
  }
}

function orderText(orders) {
  if (!orders || !orders.length) return "-";
  return orders.map((o) => {
    const n = {};
    for (const i of o.ingredients) n[i] = (n[i] || 0) + 1;
    return Object.entries(n).map(([k, v]) => v + " " + k + (v > 1 ? "s" : "")).join(" + ") + " soup";
  }).join(", ");
}

document.addEventListener("keydown", (ev) => {
  const action = KEYS[ev.key];
  if (!action) return;
  ev.preventDefault();
  if (socket && socket.readyState === WebSocket.OPEN && document.body.dataset.phase === "running")
    socket.send(JSON.stringify({ action }));
});

// ------------------------------------------------------------------------------- drawing
const TERRAIN = { " ": "#e9dfc8", X: "#b08556", O: "#b08556", T: "#b08556", P: "#b08556", D: "#b08556",
                  S: "#8d99a6" };

function draw(state) {
  const ctx = $("kitchen").getContext("2d");
  ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
  for (let y = 0; y < grid.length; y++) {
    for (let x = 0; x < grid[y].length; x++) drawTile(ctx, grid[y][x], x, y);
  }
  for (const o of state.objects) {
    const [x, y] = o.position;
    if (grid[y][x] === "P") drawPot(ctx, o, x, y);
    else drawObject(ctx, o, x * TILE + TILE / 2, y * TILE + TILE / 2, 1);
  }
  state.players.forEach((p, i) => drawChef(ctx, p, i));
}

function drawTile(ctx, ch, x, y) {
  const px = x * TILE, py = y * TILE;
  ctx.fillStyle = TERRAIN[ch] || "#e9dfc8";
  ctx.fillRect(px, py, TILE, TILE);
  ctx.strokeStyle = ch === " " ? "#dccfb3" : "#7d5a36";
  ctx.lineWidth = 1;
  ctx.strokeRect(px + 0.5, py + 0.5, TILE - 1, TILE - 1);
  const cx = px + TILE / 2, cy = py + TILE / 2;
  if (ch === "O" || ch === "T") {
    ctx.fillStyle = "#6e4f2d";
    ctx.fillRect(px + 6, py + 6, TILE - 12, TILE - 12);
    const kind = ch === "O" ? "onion" : "tomato";
    for (const [dx, dy] of [[-10, -8], [10, -8], [0, 9]]) drawObject(ctx, { name: kind }, cx + dx, cy + dy, 0.8);
  } else if (ch === "D") {
    ctx.fillStyle = "#6e4f2d";
    ctx.fillRect(px + 6, py + 6, TILE - 12, TILE - 12);
    for (const dy of [6, 0, -6]) drawObject(ctx, { name: "dish" }, cx, cy + dy, 0.9);
  } else if (ch === "P") {
    ctx.fillStyle = "#3b3b3b";
    ctx.beginPath(); ctx.arc(cx, cy + 2, TILE * 0.36, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = "#555";
    ctx.fillRect(px + 6, cy - 3, 8, 6); ctx.fillRect(px + TILE - 14, cy - 3, 8, 6);
  } else if (ch === "S") {
    ctx.fillStyle = "#e8edf2";
    ctx.fillRect(px + 8, py + 8, TILE - 16, TILE - 16);
    ctx.fillStyle = "#4b5866";
    ctx.font = "bold 11px system-ui"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    ctx.fillText("SERVE", cx, cy);
  }
}

function drawObject(ctx, o, cx, cy, scale) {
  const r = 9 * scale;
  if (o.name === "onion") {
    ctx.fillStyle = "#e0b43a"; ctx.strokeStyle = "#8a6a12";
    ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  } else if (o.name === "tomato") {
    ctx.fillStyle = "#d8392b"; ctx.strokeStyle = "#7a1a12";
    ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  } else if (o.name === "dish" || o.name === "soup") {
    ctx.fillStyle = "#ffffff"; ctx.strokeStyle = "#777";
    ctx.beginPath(); ctx.ellipse(cx, cy, r * 1.5, r * 1.1, 0, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    if (o.name === "soup") {
      ctx.fillStyle = o.is_ready ? "#e8872a" : "#c9a15a";
      ctx.beginPath(); ctx.ellipse(cx, cy, r * 1.05, r * 0.75, 0, 0, 2 * Math.PI); ctx.fill();
    }
  }
}

function drawPot(ctx, soup, x, y) {
  const px = x * TILE, py = y * TILE, cx = px + TILE / 2, cy = py + TILE / 2 + 2;
  const ings = soup._ingredients || [];
  if (soup.is_ready || soup.is_cooking) {
    ctx.fillStyle = soup.is_ready ? "#e8872a" : "#c9a15a";
    ctx.beginPath(); ctx.arc(cx, cy, TILE * 0.28, 0, 2 * Math.PI); ctx.fill();
  }
  ings.forEach((ing, k) => drawObject(ctx, ing, cx + (k - (ings.length - 1) / 2) * 13, cy, 0.7));
  if (soup.is_cooking || soup.is_ready) {  // cooking progress under the pot
    const frac = soup.is_ready ? 1 : Math.max(0, soup.cooking_tick) / soup.cook_time;
    ctx.fillStyle = "#222"; ctx.fillRect(px + 8, py + TILE - 11, TILE - 16, 7);
    ctx.fillStyle = soup.is_ready ? "#3fbf4a" : "#f0c419";
    ctx.fillRect(px + 9, py + TILE - 10, (TILE - 18) * frac, 5);
    if (soup.is_ready) {
      ctx.fillStyle = "#fff"; ctx.font = "bold 11px system-ui"; ctx.textAlign = "center";
      ctx.textBaseline = "top"; ctx.fillText("READY", cx, py + 2);
    }
  }
}

function drawChef(ctx, p, i) {
  const [x, y] = p.position, [ox, oy] = p.orientation;
  const cx = x * TILE + TILE / 2, cy = y * TILE + TILE / 2, r = TILE * 0.3;
  ctx.fillStyle = CHEF_COLOURS[i];
  ctx.beginPath();  // a nose pointing where the chef faces
  ctx.moveTo(cx + ox * (r + 12), cy + oy * (r + 12));
  ctx.lineTo(cx - oy * r * 0.7 + ox * r * 0.4, cy + ox * r * 0.7 + oy * r * 0.4);
  ctx.lineTo(cx + oy * r * 0.7 + ox * r * 0.4, cy - ox * r * 0.7 + oy * r * 0.4);
  ctx.closePath(); ctx.fill();
  ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill();
  ctx.lineWidth = i === seat ? 4 : 2;
  ctx.strokeStyle = i === seat ? "#ffffff" : "#1d1d1d";
  ctx.stroke();
  ctx.fillStyle = "#fff"; ctx.font = "bold 13px system-ui"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
  ctx.fillText(i === seat ? "you" : String(i + 1), cx, cy);
  ctx.lineWidth = 1;
  if (p.held_object) drawObject(ctx, p.held_object, cx + ox * r * 0.9, cy + oy * r * 0.9, 0.85);
}

$("again").onclick = () => {
  if (config && config.study) { $("again").textContent = "Continue"; studyStep("/api/study/next", {}); }
  else location.href = "/";
};
start();
