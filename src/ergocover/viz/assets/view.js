(function(){
'use strict';
var D = JSON.parse(document.getElementById('run-data').textContent);
var canvas = document.getElementById('domain');
var ctx = canvas.getContext('2d');
var slider = document.getElementById('time-slider');
var play = document.getElementById('play');
var readout = document.getElementById('time-readout');
var speed = document.getElementById('speed');
var F = D.t.length, N = D.positions[0].length;
var W = canvas.width, H = canvas.height, pad = 6;
var scale = Math.min((W - 2*pad) / D.upper[0], (H - 2*pad) / D.upper[1]);
var COLORS = ['#1f77b4','#d62728','#2ca02c','#9467bd','#ff7f0e','#8c564b','#e377c2',
              '#7f7f7f','#bcbd22','#17becf'];
function col(j){ return COLORS[j % COLORS.length]; }
function X(x){ return pad + x*scale; }
function Y(y){ return H - pad - y*scale; }
function layer(name){ var el = document.getElementById('layer-' + name); return el && el.checked; }
slider.max = String(F - 1);
var frame = 0, timer = null, drawn = [];

var densCanvas = null;
if (D.density && !D.density.uniform) {
  var s = D.density.shape; densCanvas = document.createElement('canvas');
  densCanvas.width = s[0]; densCanvas.height = s[1];
  var dctx = densCanvas.getContext('2d'), img = dctx.createImageData(s[0], s[1]);
  for (var i = 0; i < s[0]; i++) { for (var j = 0; j < s[1]; j++) {
    var v = D.density.values[i][j], k = 4*((s[1]-1-j)*s[0] + i);
    img.data[k] = 255 - 0.30*v; img.data[k+1] = 255 - 0.16*v; img.data[k+2] = 255;
    img.data[k+3] = 255; } }
  dctx.putImageData(img, 0, 0);
}
var cov = D.coverage_grid, covCanvas = document.createElement('canvas');
covCanvas.width = cov.cells; covCanvas.height = cov.cells;
var cctx = covCanvas.getContext('2d'), cimg = cctx.createImageData(cov.cells, cov.cells);
var LEVELS = cov.levels || 1, TINT = LEVELS > 1 ? 150 : 70;
// the share of a cell seen by frame f: 0 or 1 in 2-D; in 3-D the share of its x-y column's
// free volume, in steps of 1/LEVELS (first_frame[i][j][k-1]: the frame it reaches k/LEVELS)
function seenShare(i, j, f){
  var ff = cov.first_frame[i][j];
  if (LEVELS === 1) { return ff >= 0 && ff <= f ? 1 : 0; }
  var n = 0; for (var q = 0; q < LEVELS; q++) { if (ff[q] >= 0 && ff[q] <= f) { n++; } }
  return n / LEVELS;
}
function paintCoverage(f){
  for (var i = 0; i < cov.cells; i++) { for (var j = 0; j < cov.cells; j++) {
    var k = 4*((cov.cells-1-j)*cov.cells + i);
    cimg.data[k] = 46; cimg.data[k+1] = 160; cimg.data[k+2] = 67;
    cimg.data[k+3] = Math.round(TINT * seenShare(i, j, f)); } }
  cctx.putImageData(cimg, 0, 0);
}
// an agent's disk: its pair keep-out across at the canvas' scale, at most 9 px, at least 3 px
var AGENT_R = D.agent_keepout > 0 ? Math.max(1.5, Math.min(4.5, 0.5*D.agent_keepout*scale)) : 4.5;
var SH = D.shapes, blockedCanvas = null;
if (SH && SH.blocked) {
  var bs = SH.blocked.shape; blockedCanvas = document.createElement('canvas');
  blockedCanvas.width = bs[0]; blockedCanvas.height = bs[1];
  var bctx = blockedCanvas.getContext('2d'), bimg = bctx.createImageData(bs[0], bs[1]);
  for (var bi = 0; bi < bs[0]; bi++) { for (var bj = 0; bj < bs[1]; bj++) {
    var bk = 4*((bs[1]-1-bj)*bs[0] + bi), blk = SH.blocked.values[bi][bj] === 1;
    bimg.data[bk] = 110; bimg.data[bk+1] = 110; bimg.data[bk+2] = 110;
    bimg.data[bk+3] = blk ? 235 : 0; } }
  bctx.putImageData(bimg, 0, 0);
}
function shapeShift(f, k){
  if (!SH.offsets) { return [0, 0]; }
  var o = SH.offsets[f][k]; return o ? o : [0, 0];
}
function outlinePath(line, d){
  ctx.beginPath();
  for (var i = 0; i < line.length; i++) {
    var px = X(line[i][0] + d[0]), py = Y(line[i][1] + d[1]);
    if (i === 0) { ctx.moveTo(px, py); } else { ctx.lineTo(px, py); }
  }
  ctx.closePath();
}
function drawShapes(f){
  if (blockedCanvas) {
    var b = SH.blocked;
    ctx.drawImage(blockedCanvas, X(b.lower[0]), Y(b.upper[1]),
                  (b.upper[0]-b.lower[0])*scale, (b.upper[1]-b.lower[1])*scale);
  }
  for (var q = 0; q < SH.keepouts.length; q++) {
    outlinePath(SH.keepouts[q], shapeShift(f, SH.keepout_shape[q]));
    ctx.setLineDash([4, 3]); ctx.strokeStyle = '#b55'; ctx.stroke(); ctx.setLineDash([]);
  }
  for (var r = 0; r < SH.faces.length; r++) {
    outlinePath(SH.faces[r], shapeShift(f, SH.face_shape[r]));
    ctx.fillStyle = 'rgba(120,120,120,0.85)'; ctx.fill();
  }
}
function centersAt(f){ var c = D.obstacles.centers; return c[D.obstacles.moving ? f : 0]; }
function isActive(f, j){ return !D.active || D.active[f][j] === 1; }

function draw(){
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = '#fff'; ctx.fillRect(0, 0, W, H);
  var bw = D.upper[0]*scale, bh = D.upper[1]*scale;
  ctx.imageSmoothingEnabled = false;
  if (densCanvas && layer('density')) { ctx.drawImage(densCanvas, X(0), Y(D.upper[1]), bw, bh); }
  if (layer('coverage')) { paintCoverage(frame); ctx.drawImage(covCanvas, X(0), Y(D.upper[1]), bw, bh); }
  ctx.strokeStyle = '#333'; ctx.lineWidth = 1; ctx.strokeRect(X(0), Y(D.upper[1]), bw, bh);
  if (layer('obstacles')) {
    var c = centersAt(frame);
    for (var m = 0; m < D.obstacles.radius.length; m++) {
      ctx.beginPath(); ctx.arc(X(c[m][0]), Y(c[m][1]), D.obstacles.keepout[m]*scale, 0, 2*Math.PI);
      ctx.setLineDash([4, 3]); ctx.strokeStyle = '#b55'; ctx.stroke(); ctx.setLineDash([]);
      ctx.beginPath(); ctx.arc(X(c[m][0]), Y(c[m][1]), D.obstacles.radius[m]*scale, 0, 2*Math.PI);
      ctx.fillStyle = 'rgba(120,120,120,0.85)'; ctx.fill();
    }
    if (SH) { drawShapes(frame); }
  }
  if (layer('trails')) {
    for (var j = 0; j < N; j++) {
      ctx.beginPath(); var started = false;
      for (var f = 0; f <= frame; f++) {
        var p = D.positions[f][j];
        if (p[0] === null || !isActive(f, j)) { started = false; continue; }
        if (!started) { ctx.moveTo(X(p[0]), Y(p[1])); started = true; }
        else { ctx.lineTo(X(p[0]), Y(p[1])); }
      }
      ctx.strokeStyle = col(j); ctx.globalAlpha = 0.7; ctx.lineWidth = 1.2; ctx.stroke();
      ctx.globalAlpha = 1;
    }
  }
  drawn = [];
  for (var a = 0; a < N; a++) {
    var q = D.positions[frame][a];
    if (q[0] === null || !isActive(frame, a)) { drawn.push(null); continue; }
    drawn.push([X(q[0]), Y(q[1])]);
    if (layer('agents')) {
      ctx.beginPath(); ctx.arc(X(q[0]), Y(q[1]), AGENT_R, 0, 2*Math.PI);
      ctx.fillStyle = col(a); ctx.fill();
      if (AGENT_R >= 2.5) { ctx.strokeStyle = '#000'; ctx.stroke(); }
      if (layer('coverage')) {
        ctx.beginPath(); ctx.arc(X(q[0]), Y(q[1]), D.sensor_radius*scale, 0, 2*Math.PI);
        ctx.strokeStyle = col(a); ctx.globalAlpha = 0.5; ctx.stroke(); ctx.globalAlpha = 1;
      }
    }
  }
  var phi = D.phi[frame], cv = D.coverage[frame];
  readout.textContent = 't = ' + D.t[frame].toFixed(3) + ' s   phi = ' +
    (phi === null ? 'n/a' : phi.toExponential(3)) + '   coverage = ' +
    (cv === null ? 'n/a' : (100*cv).toFixed(1) + ' %');
  charts.forEach(function(ch){ ch.cursor(frame); });
}

function Chart(id, key, logy){
  var svg = document.getElementById(id);
  var w = +svg.getAttribute('width'), h = +svg.getAttribute('height');
  var L = 58, R = 22, T = 22, B = 28, NS = 'http://www.w3.org/2000/svg';
  var ys = D[key], t = D.t, t1 = t[F-1] || 1;
  var vals = ys.filter(function(v){ return v !== null && (!logy || v > 0); });
  var lo = Math.min.apply(null, vals.length ? vals : [1]), hi = Math.max.apply(null, vals.length ? vals : [1]);
  if (!logy) { lo = 0; hi = Math.max(hi, key === 'coverage' ? 1 : hi); }
  if (hi <= lo) { hi = lo * 2 + 1e-12; }
  function ty(v){ var a = logy ? Math.log10(v) : v, l = logy ? Math.log10(lo) : lo,
                  u = logy ? Math.log10(hi) : hi; return T + (1 - (a - l)/(u - l))*(h - T - B); }
  function tx(v){ return L + v/t1*(w - L - R); }
  function el(name, attrs){ var e = document.createElementNS(NS, name);
    for (var k in attrs) { e.setAttribute(k, attrs[k]); } svg.appendChild(e); return e; }
  el('rect', {x: L, y: T, width: w-L-R, height: h-T-B, fill: 'none', stroke: '#999'});
  var title = el('text', {x: w/2, y: 15, 'text-anchor': 'middle'});
  title.textContent = key === 'phi' ? 'phi(t) (log scale)' : 'coverage(t)';
  var ticks = logy ? [lo, Math.sqrt(lo*hi), hi] : [0, 0.25*hi, 0.5*hi, 0.75*hi, hi];
  ticks.forEach(function(v){ var tt = el('text', {x: L-4, y: ty(v)+4, 'text-anchor': 'end'});
    tt.textContent = logy ? v.toExponential(1) : v.toFixed(2); });
  [0, 0.5*t1, t1].forEach(function(v){ var tt = el('text', {x: tx(v), y: h-10, 'text-anchor': 'middle'});
    tt.textContent = v.toFixed(2); });
  var d = '';
  for (var i = 0; i < F; i++) { var v = ys[i]; if (v === null || (logy && v <= 0)) { continue; }
    d += (d ? ' L' : 'M') + tx(t[i]).toFixed(1) + ' ' + ty(v).toFixed(1); }
  el('path', {d: d || 'M0 0', fill: 'none', stroke: key === 'phi' ? '#1f77b4' : '#2e7d32',
              'stroke-width': 1.8, 'class': 'series'});
  var cur = el('line', {id: 'cursor-' + key, x1: L, x2: L, y1: T, y2: h-B, stroke: '#d62728',
                        'stroke-width': 1.5});
  svg.addEventListener('click', function(ev){
    var r = svg.getBoundingClientRect(), tv = ((ev.clientX - r.left) - L)/(w - L - R)*t1;
    var best = 0; for (var i = 0; i < F; i++) { if (Math.abs(t[i] - tv) < Math.abs(t[best] - tv)) { best = i; } }
    setFrame(best);
  });
  return {cursor: function(f){ var x = tx(t[f]); cur.setAttribute('x1', x); cur.setAttribute('x2', x); }};
}
var charts = [Chart('chart-phi', 'phi', true), Chart('chart-coverage', 'coverage', false)];

function setFrame(f){ frame = Math.max(0, Math.min(F - 1, f|0)); slider.value = String(frame); draw(); }
slider.addEventListener('input', function(){ setFrame(+slider.value); });
function stop(){ if (timer !== null) { clearInterval(timer); timer = null; } play.textContent = 'Play'; }
play.addEventListener('click', function(){
  if (timer !== null) { stop(); return; }
  if (frame >= F - 1) { setFrame(0); }
  play.textContent = 'Pause';
  timer = setInterval(function(){
    var step = Math.max(1, Math.round(+speed.value * F / 400));
    if (frame >= F - 1) { stop(); return; }
    setFrame(frame + step);
  }, 40);
});
['density', 'obstacles', 'trails', 'agents', 'coverage'].forEach(function(name){
  var el = document.getElementById('layer-' + name); if (el) { el.addEventListener('change', draw); } });
window.ergocoverView = {
  setFrame: setFrame, frame: function(){ return frame; }, frames: F,
  agentPixels: function(){ return drawn; }, playing: function(){ return timer !== null; },
  agentRadius: AGENT_R, seenShare: seenShare
};
setFrame(F - 1);
})();
