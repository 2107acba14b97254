// cwi teleop page: streams the WebXR headset and controller poses to the server (message schema:
// cwi/deploy/teleop/messages.py) and shows the server's hold state. Plain JS, nothing fetched.
// `?test=1` replays a scripted controller trajectory (no headset needed). `?token=...` (required
// when the server binds beyond loopback) authenticates the first load; the server answers with
// a cookie that authenticates the rest (this script, reloads, the WebSocket), so the token is
// taken out of the address bar (and the history) at once.
'use strict';

const VERSION = 1;
const params = new URLSearchParams(location.search);
const TEST = params.has('test') && params.get('test') !== '0';
if (params.has('token')) {
  params.delete('token');
  const query = params.toString();
  history.replaceState(null, '', location.pathname + (query ? '?' + query : '') + location.hash);
}
const WS_URL = (location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws';
const MAX_BUFFERED = 16384;  // bytes queued: skip frames rather than send stale ones late

let ws = null;
let lastStatus = null;
let lastError = '';
let sent = 0;

function connect() {
  ws = new WebSocket(WS_URL);
  ws.onopen = () => { if (TEST) startTest(); };
  ws.onmessage = (event) => {
    let msg;
    try { msg = JSON.parse(event.data); } catch (e) { return; }
    if (msg.type === 'status') lastStatus = msg;
    if (msg.type === 'error') lastError = (msg.field || 'message') + ': ' + msg.error;
    render();
  };
  ws.onclose = () => { lastStatus = null; render(); setTimeout(connect, 1000); };
}

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN && ws.bufferedAmount < MAX_BUFFERED) {
    ws.send(JSON.stringify(obj));
    sent += 1;
  }
}

function render() {
  const state = document.getElementById('state');
  if (!lastStatus) {
    state.className = 'off';
    state.textContent = 'disconnected';
  } else {
    state.className = lastStatus.hold ? 'hold' : 'active';
    state.textContent = lastStatus.status;
  }
  document.getElementById('info').textContent =
    (TEST ? 'TEST INPUT (scripted trajectory)\n' : '') + 'sent ' + sent +
    (lastStatus ? '\nreceived ' + lastStatus.received + ', rejected ' + lastStatus.rejected +
      '\nloco ' + JSON.stringify(lastStatus.loco) + '\nhead ' + JSON.stringify(lastStatus.head)
      : '') + (lastError ? '\nlast error: ' + lastError : '');
}

const clamp = (x, lo, hi) => Math.min(hi, Math.max(lo, x));

function poseOf(transform) {
  const p = transform.position;
  const q = transform.orientation;
  return { pos: [p.x, p.y, p.z], quat: [q.x, q.y, q.z, q.w] };
}

function controllerOf(source, frame, space) {
  if (!source.gripSpace) return null;
  const pose = frame.getPose(source.gripSpace, space);
  if (!pose) return null;
  const pad = source.gamepad;
  return Object.assign(poseOf(pose.transform), {
    buttons: pad ? Array.from(pad.buttons, (b) => clamp(Math.max(b.value, b.pressed ? 1 : 0), 0, 1)).slice(0, 16) : [],
    axes: pad ? Array.from(pad.axes, (a) => clamp(a, -1, 1)).slice(0, 8) : [],
  });
}

async function enterXr(mode) {
  const session = await navigator.xr.requestSession(mode, { requiredFeatures: ['local-floor'] });
  const canvas = document.createElement('canvas');
  const gl = canvas.getContext('webgl', { xrCompatible: true });
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
  const space = await session.requestReferenceSpace('local-floor');
  const alpha = mode === 'immersive-ar' ? 0.25 : 1.0;
  const onFrame = (time, frame) => {
    session.requestAnimationFrame(onFrame);
    const viewer = frame.getViewerPose(space);
    if (viewer) {
      const msg = { v: VERSION, type: 'xr', t: time / 1000, head: poseOf(viewer.transform),
        left: null, right: null };
      for (const source of session.inputSources) {
        if (source.handedness === 'left' || source.handedness === 'right') {
          msg[source.handedness] = controllerOf(source, frame, space);
        }
      }
      send(msg);
    }
    // The whole view is the hold display: green follows, red holds, grey disconnected.
    const layer = session.renderState.baseLayer;
    gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
    if (!lastStatus) gl.clearColor(0.3, 0.3, 0.3, alpha);
    else if (lastStatus.hold) gl.clearColor(0.5, 0.05, 0.05, alpha);
    else gl.clearColor(0.05, 0.4, 0.1, alpha);
    gl.clear(gl.COLOR_BUFFER_BIT);
  };
  session.requestAnimationFrame(onFrame);
}

// Test input: a deterministic trajectory (tests/deploy/test_teleop_browser.py mirrors it).
// Still for the first TEST_START_S (calibration happens there), then the left hand bobs up and
// down, the right hand forward and back (0.1 m, 2 s period), the head turns (0.3 rad, 4 s), the
// left stick ramps to full forward over 4 s; the grips (dead-man) are released for
// 5 s <= u < 5.5 s.
const TEST_START_S = 0.5;

function scripted(s) {
  const u = Math.max(0, s - TEST_START_S);
  const w = Math.sin(2 * Math.PI * u / 2);
  const yaw = 0.3 * Math.sin(2 * Math.PI * u / 4);
  const grip = (u >= 5 && u < 5.5) ? 0 : 1;
  const identity = [0, 0, 0, 1];
  return {
    v: VERSION, type: 'xr', t: s,
    head: { pos: [0, 1.65, 0], quat: [0, Math.sin(yaw / 2), 0, Math.cos(yaw / 2)] },
    left: { pos: [-0.2, 0.8 + 0.1 * w, -0.05], quat: identity, buttons: [0, grip, 0, 0, 0, 0],
      axes: [0, 0, 0, -Math.min(u / 4, 1)] },
    right: { pos: [0.2, 0.8, -0.05 - 0.1 * w], quat: identity, buttons: [0, grip, 0, 0, 0, 0],
      axes: [0, 0, 0, 0] },
  };
}

let testTimer = null;
function startTest() {
  if (testTimer !== null) clearInterval(testTimer);
  const t0 = performance.now();
  send(scripted(0));
  send({ v: VERSION, type: 'calibrate' });
  testTimer = setInterval(() => send(scripted((performance.now() - t0) / 1000)), 1000 / 60);
}

document.getElementById('calibrate').onclick = () => send({ v: VERSION, type: 'calibrate' });
if (navigator.xr) {
  for (const [id, mode] of [['enter-vr', 'immersive-vr'], ['enter-ar', 'immersive-ar']]) {
    navigator.xr.isSessionSupported(mode).then((ok) => {
      const button = document.getElementById(id);
      button.disabled = !ok;
      button.onclick = () => enterXr(mode).catch((e) => { lastError = String(e); render(); });
    });
  }
} else {
  lastError = 'WebXR is not available (needs https or localhost; see adb reverse)';
}
render();
connect();
