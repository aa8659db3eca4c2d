// The report page's plotter (mas report): canvas plots of the run's columns with zoom, pan,
// hover readout and shaded spans, and the timeline of faults and restarts. No dependencies.
// When done it writes what it plotted (per line: points, first, last, sum) into #plotted.
(function () {
  'use strict';
  var D = JSON.parse(document.getElementById('data').textContent);
  var T = D.columns.t || [];
  var DASH = [[], [9, 6], [2.5, 4], [11, 4, 2.5, 4], [18, 6]];
  var M = { l: 78, r: 18, t: 16, b: 46 };
  var KIND = { fault: '#e6a000', down: '#e63c3c', outage: '#3c5ae6' };
  var spanColor = {};
  var nSpan = 0;
  function spanRgb(label) {
    if (!(label in spanColor)) { spanColor[label] = D.span_palette[nSpan % D.span_palette.length]; nSpan++; }
    return spanColor[label];
  }
  function lineColor(i) { return i === 0 ? '#000000' : D.palette[(i - 1) % 10]; }
  function alpha(hex, a) {
    var n = parseInt(hex.slice(1), 16);
    return 'rgba(' + (n >> 16) + ',' + ((n >> 8) & 255) + ',' + (n & 255) + ',' + a + ')';
  }
  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }
  // "z_j,1(t)" as [["z", 0], ["j,1", 1], ["(t)", 0]]: a subscript runs over letters, digits
  // and inner commas after "_"
  function pieces(text) {
    var out = [], re = /_([A-Za-z0-9]+(?:,[A-Za-z0-9]+)*)/g, last = 0, m;
    while ((m = re.exec(text)) !== null) {
      if (m.index > last) out.push([text.slice(last, m.index), 0]);
      out.push([m[1], 1]); last = re.lastIndex;
    }
    if (last < text.length) out.push([text.slice(last), 0]);
    return out;
  }
  function rich(e, text) {
    pieces(text).forEach(function (p) {
      if (p[1]) e.appendChild(el('sub', null, p[0])); else e.appendChild(document.createTextNode(p[0]));
    });
    return e;
  }
  // draws `text` with its subscripts at (x, y), left-aligned, middle baseline; returns its width
  function richText(ctx, text, x, y, size, measure) {
    var w = 0;
    pieces(text).forEach(function (p) {
      ctx.font = (p[1] ? Math.round(size * 0.72) : size) + 'px "DejaVu Sans", Arial, sans-serif';
      if (!measure) ctx.fillText(p[0], x + w, y + (p[1] ? size * 0.3 : 0));
      w += ctx.measureText(p[0]).width;
    });
    return w;
  }
  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(3);
    return String(parseFloat(v.toPrecision(6)));
  }
  // the first index with T[i] >= x
  function lower(x) {
    var lo = 0, hi = T.length;
    while (lo < hi) { var m = (lo + hi) >> 1; if (T[m] < x) lo = m + 1; else hi = m; }
    return lo;
  }
  function ticks(a, b, n) {
    var span = b - a;
    if (!(span > 0)) return [a];
    var raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw))), s = raw / p;
    var step = (s < 1.5 ? 1 : s < 3.5 ? 2 : s < 7.5 ? 5 : 10) * p;
    var out = [];
    for (var v = Math.ceil(a / step) * step; v <= b + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return out;
  }
  function tickLabel(v, step) {
    var d = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return Math.abs(v) >= 1e5 || (step < 1e-4 && v !== 0) ? v.toExponential(2) : v.toFixed(Math.min(d, 8));
  }
  function stats(y) {
    var c = 0, sum = 0, first = null, last = null;
    for (var i = 0; i < y.length; i++) {
      var v = y[i];
      if (v === null || !isFinite(v)) continue;
      if (first === null) first = v;
      last = v; c++; sum += v;
    }
    return { count: c, first: first, last: last, sum: sum };
  }
  // the data's extent, and a robust y range (5th-95th percentile +- 40 %) when spikes dominate
  function yRange(lines, band, robust) {
    var lo = Infinity, hi = -Infinity, sample = [];
    lines.forEach(function (l) {
      var y = l.y, stride = Math.max(1, Math.floor(y.length / 20000));
      for (var i = 0; i < y.length; i++) {
        var v = y[i];
        if (v === null || !isFinite(v)) continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
        if (i % stride === 0) sample.push(v);
      }
    });
    if (band) { lo = Math.min(lo, -band.nu); hi = Math.max(hi, band.nu); }
    if (!(hi >= lo)) { lo = -1; hi = 1; }
    if (hi === lo) { lo -= 1; hi += 1; }
    var clipped = false;
    if (sample.length > 20 && robust) {
      sample.sort(function (a, b) { return a - b; });
      var p5 = sample[Math.floor(0.05 * (sample.length - 1))], p95 = sample[Math.ceil(0.95 * (sample.length - 1))];
      var w = Math.max(p95 - p5, 1e-12), rlo = p5 - 0.4 * w, rhi = p95 + 0.4 * w;
      if (hi - lo > 3 * (rhi - rlo)) { lo = Math.max(lo, rlo); hi = Math.min(hi, rhi); clipped = true; }
    }
    var pad = 0.05 * (hi - lo);
    return { y0: lo - pad, y1: hi + pad, clipped: clipped };
  }

  // A zoomable canvas: draws with `paint(ctx, view, map)`, reports hover with `hover(x, y)`.
  function Canvas(host, height, home, opts) {
    var self = this;
    self.home = home; self.view = Object.assign({}, home); self.opts = opts;
    self.M = Object.assign({}, M, opts.margin || {});
    self.box = el('div', 'plotbox');
    self.canvas = el('canvas');
    self.tip = el('div', 'tip');
    self.box.appendChild(self.canvas); self.box.appendChild(self.tip);
    host.appendChild(self.box);
    self.height = height;
    var drag = null;
    function pos(ev) { var r = self.canvas.getBoundingClientRect(); return { x: ev.clientX - r.left, y: ev.clientY - r.top }; }
    self.canvas.addEventListener('wheel', function (ev) {
      ev.preventDefault();
      var p = pos(ev), f = ev.deltaY > 0 ? 1.2 : 1 / 1.2, v = self.view, m = self.map();
      if (ev.shiftKey && !opts.fixedY) {
        var y = m.iy(p.y); v.y0 = y + (v.y0 - y) * f; v.y1 = y + (v.y1 - y) * f;
      } else {
        var x = m.ix(p.x); v.x0 = x + (v.x0 - x) * f; v.x1 = x + (v.x1 - x) * f;
      }
      self.draw();
    }, { passive: false });
    self.canvas.addEventListener('mousedown', function (ev) {
      drag = { a: pos(ev), b: pos(ev), pan: ev.shiftKey, view: Object.assign({}, self.view) };
    });
    window.addEventListener('mousemove', function (ev) {
      if (drag) {
        drag.b = pos(ev);
        if (drag.pan) {
          var m = self.map(), dx = m.ix(drag.a.x) - m.ix(drag.b.x), dy = m.iy(drag.a.y) - m.iy(drag.b.y);
          self.view = { x0: drag.view.x0 + dx, x1: drag.view.x1 + dx, y0: drag.view.y0 + (opts.fixedY ? 0 : dy), y1: drag.view.y1 + (opts.fixedY ? 0 : dy) };
        }
        self.draw();
      }
    });
    window.addEventListener('mouseup', function () {
      if (!drag) return;
      var d = drag; drag = null;
      if (!d.pan && Math.abs(d.a.x - d.b.x) > 4) {
        var m = self.map(), v = self.view;
        var x0 = m.ix(Math.min(d.a.x, d.b.x)), x1 = m.ix(Math.max(d.a.x, d.b.x));
        var y0 = v.y0, y1 = v.y1;
        if (!opts.fixedY && Math.abs(d.a.y - d.b.y) > 4) { y0 = m.iy(Math.max(d.a.y, d.b.y)); y1 = m.iy(Math.min(d.a.y, d.b.y)); }
        self.view = { x0: x0, x1: x1, y0: y0, y1: y1 };
      }
      self.draw();
    });
    self.canvas.addEventListener('dblclick', function () { self.view = Object.assign({}, self.home); self.draw(); });
    self.canvas.addEventListener('mousemove', function (ev) { if (!drag) self.hover(pos(ev)); });
    self.canvas.addEventListener('mouseleave', function () { self.tip.style.display = 'none'; self.draw(); });
    self.dragBox = function () { return drag && !drag.pan ? drag : null; };
  }
  Canvas.prototype.map = function () {
    var mg = this.M;
    var w = this.width, h = this.height, v = this.view;
    var pw = w - mg.l - mg.r, ph = h - mg.t - mg.b;
    return {
      pw: pw, ph: ph, l: mg.l, t: mg.t,
      x: function (x) { return mg.l + (x - v.x0) / (v.x1 - v.x0) * pw; },
      y: function (y) { return mg.t + (v.y1 - y) / (v.y1 - v.y0) * ph; },
      ix: function (px) { return v.x0 + (px - mg.l) / pw * (v.x1 - v.x0); },
      iy: function (py) { return v.y1 - (py - mg.t) / ph * (v.y1 - v.y0); }
    };
  };
  Canvas.prototype.draw = function (cross) {
    var mg = this.M;
    var dpr = window.devicePixelRatio || 1, c = this.canvas;
    this.width = Math.max(320, this.box.clientWidth);
    c.width = Math.round(this.width * dpr); c.height = Math.round(this.height * dpr);
    c.style.width = this.width + 'px'; c.style.height = this.height + 'px';
    var ctx = c.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = '#fff'; ctx.fillRect(0, 0, this.width, this.height);
    var m = this.map(), v = this.view;
    // grid and axes
    ctx.font = '12px "DejaVu Sans", Arial, sans-serif'; ctx.fillStyle = '#222'; ctx.strokeStyle = '#e4e4e4'; ctx.lineWidth = 1;
    var xt = ticks(v.x0, v.x1, Math.max(3, Math.floor(m.pw / 90)));
    var xs = xt.length > 1 ? xt[1] - xt[0] : 1;
    ctx.textAlign = 'center'; ctx.textBaseline = 'top';
    xt.forEach(function (x) {
      var px = Math.round(m.x(x)) + 0.5;
      ctx.beginPath(); ctx.moveTo(px, mg.t); ctx.lineTo(px, mg.t + m.ph); ctx.stroke();
      ctx.fillText(tickLabel(x, xs), px, mg.t + m.ph + 6);
    });
    ctx.fillText('t [s]', mg.l + m.pw / 2, mg.t + m.ph + 24);
    if (this.opts.lanes) {
      ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
      this.opts.lanes.forEach(function (name, i) {
        var py = Math.round(m.y(i)) + 0.5;
        ctx.beginPath(); ctx.moveTo(mg.l, py); ctx.lineTo(mg.l + m.pw, py); ctx.stroke();
      });
    } else {
      var yt = ticks(v.y0, v.y1, Math.max(3, Math.floor(m.ph / 50)));
      var ys = yt.length > 1 ? yt[1] - yt[0] : 1;
      ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
      yt.forEach(function (y) {
        var py = Math.round(m.y(y)) + 0.5;
        ctx.beginPath(); ctx.moveTo(mg.l, py); ctx.lineTo(mg.l + m.pw, py); ctx.stroke();
        ctx.fillText(tickLabel(y, ys), mg.l - 6, py);
      });
      ctx.save(); ctx.translate(16, mg.t + m.ph / 2); ctx.rotate(-Math.PI / 2);
      ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
      var lw = richText(ctx, this.opts.yLabel, 0, 0, 14, true);
      richText(ctx, this.opts.yLabel, -lw / 2, 0, 14, false); ctx.restore();
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(mg.l, mg.t, m.pw, m.ph); ctx.clip();
    this.opts.paint(ctx, v, m);
    if (cross !== undefined) {
      ctx.strokeStyle = 'rgba(0,0,0,0.45)'; ctx.setLineDash([3, 3]); ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(Math.round(m.x(cross)) + 0.5, mg.t); ctx.lineTo(Math.round(m.x(cross)) + 0.5, mg.t + m.ph); ctx.stroke();
      ctx.setLineDash([]);
    }
    var d = this.dragBox();
    if (d) {
      ctx.fillStyle = 'rgba(0,90,200,0.10)'; ctx.strokeStyle = 'rgba(0,90,200,0.6)';
      var y0 = this.opts.fixedY ? mg.t : Math.min(d.a.y, d.b.y), hgt = this.opts.fixedY ? m.ph : Math.abs(d.a.y - d.b.y);
      ctx.fillRect(Math.min(d.a.x, d.b.x), y0, Math.abs(d.a.x - d.b.x), hgt);
      ctx.strokeRect(Math.min(d.a.x, d.b.x), y0, Math.abs(d.a.x - d.b.x), hgt);
    }
    ctx.restore();
    if (this.opts.lanes) {
      ctx.fillStyle = '#222'; ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
      this.opts.lanes.forEach(function (name, i) { ctx.fillText(name, mg.l - 6, m.y(i)); });
    }
    ctx.strokeStyle = '#333'; ctx.lineWidth = 1; ctx.strokeRect(mg.l + 0.5, mg.t + 0.5, m.pw, m.ph);
  };
  Canvas.prototype.hover = function (p) {
    var mg = this.M;
    var m = this.map();
    if (p.x < mg.l || p.x > mg.l + m.pw || p.y < mg.t || p.y > mg.t + m.ph) { this.tip.style.display = 'none'; this.draw(); return; }
    var x = m.ix(p.x), rows = this.opts.readout(x, m.iy(p.y));
    this.draw(rows.at);
    this.tip.innerHTML = '';
    var self = this;
    rows.lines.forEach(function (r) {
      var d = r.rich ? rich(el('div'), r.text) : el('div', null, r.text);
      if (r.color) { var s = el('span', 'swatch'); s.style.background = r.color; d.prepend(s); }
      self.tip.appendChild(d);
    });
    this.tip.style.display = 'block';
    var left = p.x + 16, w = this.tip.offsetWidth;
    if (left + w > this.width) left = Math.max(0, p.x - 16 - w);
    this.tip.style.left = left + 'px'; this.tip.style.top = Math.max(0, p.y - 10) + 'px';
  };

  // draws one line of `y` against T over the view, min/max per pixel column when dense
  function drawLine(ctx, y, v, m, style) {
    var i0 = Math.max(0, lower(v.x0) - 1), i1 = Math.min(T.length - 1, lower(v.x1));
    ctx.strokeStyle = style.color; ctx.lineWidth = style.width; ctx.setLineDash(DASH[style.dash % DASH.length]);
    ctx.beginPath();
    var dense = (i1 - i0) > 2 * m.pw, pen = false;
    if (!dense) {
      for (var i = i0; i <= i1; i++) {
        var val = y[i];
        if (val === null || !isFinite(val)) { pen = false; continue; }
        if (pen) ctx.lineTo(m.x(T[i]), m.y(val)); else { ctx.moveTo(m.x(T[i]), m.y(val)); pen = true; }
      }
    } else {
      var col = null, lo = 0, hi = 0, first = 0, last = 0;
      var flush = function () {
        if (col === null) return;
        if (pen) ctx.lineTo(col + 0.5, m.y(first)); else { ctx.moveTo(col + 0.5, m.y(first)); pen = true; }
        ctx.lineTo(col + 0.5, m.y(lo)); ctx.lineTo(col + 0.5, m.y(hi)); ctx.lineTo(col + 0.5, m.y(last));
      };
      for (var k = i0; k <= i1; k++) {
        var w = y[k];
        if (w === null || !isFinite(w)) { flush(); col = null; pen = false; continue; }
        var c = Math.floor(m.x(T[k]));
        if (c !== col) { flush(); col = c; lo = hi = first = w; }
        if (w < lo) lo = w;
        if (w > hi) hi = w;
        last = w;
      }
      flush();
    }
    ctx.stroke(); ctx.setLineDash([]);
  }

  function figure(host, f) {
    var wrap = el('div', 'figure');
    wrap.id = 'fig-' + f.id;
    wrap.appendChild(rich(el('h3'), f.title));
    var sub = el('p', 'caption');
    wrap.appendChild(sub);
    var row = el('div', 'row'), area = el('div', 'area'), legend = el('div', 'legend');
    row.appendChild(area); row.appendChild(legend); wrap.appendChild(row); host.appendChild(wrap);
    var lines = f.lines.map(function (l) {
      return { spec: l, y: D.columns[l.column] || [], on: true, color: lineColor(l.color) };
    });
    var r = yRange(lines, f.band, f.robust_y);
    var home = f.view || { x0: T[0], x1: T[T.length - 1], y0: r.y0, y1: r.y1 };
    if (!(home.x1 > home.x0)) home.x1 = home.x0 + 1;
    sub.textContent = f.view ? 'First view: the band after T (wheel out for the whole run).'
      : r.clipped ? 'y clipped to the bulk of the signal (5th–95th percentile ± 40 %): shift-wheel out for the peaks.' : '';
    var cv = new Canvas(area, f.id.indexOf('filter_') === 0 ? 260 : 380, home, {
      yLabel: f.y_label,
      paint: function (ctx, v, m) {
        f.spans.forEach(function (s) {
          var c = spanRgb(s.label), a = m.x(s.t0), b = m.x(s.t1);
          ctx.fillStyle = alpha(c, 0.14); ctx.fillRect(a, m.t, Math.max(1, b - a), m.ph);
          if (b - a < 6) return;
          ctx.strokeStyle = alpha(c, 0.55); ctx.lineWidth = 1;
          ctx.beginPath(); ctx.moveTo(a, m.t); ctx.lineTo(a, m.t + m.ph); ctx.moveTo(b, m.t); ctx.lineTo(b, m.t + m.ph); ctx.stroke();
        });
        if (f.band) { ctx.fillStyle = 'rgba(120,120,120,0.16)'; ctx.fillRect(m.l, m.y(f.band.nu), m.pw, m.y(-f.band.nu) - m.y(f.band.nu)); }
        ctx.strokeStyle = '#969696'; ctx.lineWidth = 1;
        ctx.beginPath(); ctx.moveTo(m.l, m.y(0)); ctx.lineTo(m.l + m.pw, m.y(0)); ctx.stroke();
        lines.forEach(function (l) { if (l.on) drawLine(ctx, l.y, v, m, { color: l.color, width: l.spec.width, dash: l.spec.dash }); });
        ctx.font = '12px "DejaVu Sans", Arial, sans-serif';
        if (f.band) {
          ctx.strokeStyle = '#5a5a5a'; ctx.lineWidth = 1.4; ctx.setLineDash([6, 4]);
          [f.band.nu, -f.band.nu].forEach(function (y) { ctx.beginPath(); ctx.moveTo(m.l, m.y(y)); ctx.lineTo(m.l + m.pw, m.y(y)); ctx.stroke(); });
          ctx.setLineDash([]); ctx.fillStyle = '#5a5a5a'; ctx.textAlign = 'right';
          ctx.textBaseline = 'bottom'; ctx.fillText('+ν = ' + f.band.label, m.l + m.pw - 6, m.y(f.band.nu) - 2);
          ctx.textBaseline = 'top'; ctx.fillText('−ν = −' + f.band.label, m.l + m.pw - 6, m.y(-f.band.nu) + 2);
        }
        if (f.t_line !== null && f.t_line !== undefined) {
          var px = m.x(f.t_line);
          ctx.strokeStyle = '#464646'; ctx.lineWidth = 2; ctx.setLineDash(DASH[3]);
          ctx.beginPath(); ctx.moveTo(px, m.t); ctx.lineTo(px, m.t + m.ph); ctx.stroke(); ctx.setLineDash([]);
          ctx.fillStyle = '#464646'; ctx.textAlign = 'left'; ctx.textBaseline = 'top'; ctx.fillText('T = ' + f.t_line + ' s', px + 5, m.t + 4);
        }
      },
      readout: function (x) {
        var i = Math.min(T.length - 1, lower(x));
        if (i > 0 && Math.abs(T[i - 1] - x) < Math.abs(T[i] - x)) i--;
        var out = [{ text: 't = ' + fmt(T[i]) + ' s' }];
        lines.forEach(function (l) { if (l.on) out.push({ text: l.spec.label + ' = ' + fmt(l.y[i] === null ? NaN : l.y[i]), color: l.color, rich: true }); });
        f.spans.forEach(function (s) { if (T[i] >= s.t0 && T[i] < s.t1) out.push({ text: s.label + ' [' + fmt(s.t0) + ', ' + fmt(s.t1) + ') s', color: spanRgb(s.label) }); });
        return { at: T[i], lines: out };
      }
    });
    lines.forEach(function (l) {
      var item = el('div', 'item'), sw = el('span', 'key');
      sw.style.borderTop = l.spec.width > 2 ? '3px solid ' + l.color : '2px ' + (l.spec.dash ? 'dashed ' : 'solid ') + l.color;
      item.appendChild(sw); item.appendChild(rich(el('span'), l.spec.label));
      item.title = 'click: hide or show';
      item.addEventListener('click', function () { l.on = !l.on; item.classList.toggle('off', !l.on); cv.draw(); });
      legend.appendChild(item);
    });
    var extra = [];
    if (f.band) extra.push(['band', 'rgba(120,120,120,0.3)', '±ν = ' + f.band.label]);
    if (f.t_line !== null && f.t_line !== undefined) extra.push(['tline', '#464646', 't = T = ' + f.t_line + ' s']);
    var seen = {};
    f.spans.forEach(function (s) { if (!seen[s.label]) { seen[s.label] = 1; extra.push(['span', alpha(spanRgb(s.label), 0.35), s.label]); } });
    extra.forEach(function (e) {
      var item = el('div', 'item static'), sw = el('span', 'key ' + e[0]);
      if (e[0] === 'tline') sw.style.borderTop = '2px dashed ' + e[1]; else sw.style.background = e[1];
      item.appendChild(sw); item.appendChild(rich(el('span'), e[2])); legend.appendChild(item);
    });
    cv.draw();
    return {
      id: f.id, canvas: cv,
      lines: lines.map(function (l) { var s = stats(l.y); s.column = l.spec.column; s.label = l.spec.label; return s; }),
      spans: f.spans.map(function (s) { return { t0: s.t0, t1: s.t1, label: s.label }; })
    };
  }

  function timeline(host, tl) {
    if (!tl.lanes.length) { host.appendChild(el('p', 'note', 'No faults, link drops, outages or restarts in this run.')); return null; }
    var n = tl.lanes.length, t1 = tl.t_end > 0 ? tl.t_end : 1;
    var home = { x0: 0, x1: t1, y0: n - 0.5, y1: -0.5 };
    var longest = tl.lanes.reduce(function (a, l) { return Math.max(a, l.length); }, 0);
    var cv = new Canvas(host, M.t + M.b + 30 * n, home, {
      lanes: tl.lanes, fixedY: true, margin: { l: Math.max(M.l, 14 + 7 * longest) },
      paint: function (ctx, v, m) {
        tl.bars.forEach(function (b) {
          var c = KIND[b.kind] || '#888', a = m.x(b.t0), w = Math.max(2, m.x(b.t1) - a), y = m.y(b.lane);
          ctx.fillStyle = alpha(c, 0.55); ctx.fillRect(a, y - 9, w, 18);
          ctx.strokeStyle = c; ctx.strokeRect(a, y - 9, w, 18);
        });
        // each lane's first bar is labelled when it fits
        var labelled = {};
        ctx.font = '11px "DejaVu Sans", Arial, sans-serif'; ctx.fillStyle = '#1a1a1a'; ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
        tl.bars.forEach(function (b) {
          var a = Math.max(m.x(b.t0), m.l), w = m.x(b.t1) - a, key = b.lane + ':' + b.label;
          if (labelled[key] || w < ctx.measureText(b.label).width + 10) return;
          labelled[key] = 1; ctx.fillText(b.label, a + 5, m.y(b.lane));
        });
        tl.marks.forEach(function (k) {
          var x = m.x(k.t), y = m.y(k.lane);
          ctx.fillStyle = /^exit/.test(k.label) && !/ rc=0$/.test(k.label) ? '#c02020' : k.kind === 'recovered' ? '#208020' : '#2a2a2a';
          ctx.beginPath(); ctx.moveTo(x, y - 11); ctx.lineTo(x - 5, y - 3); ctx.lineTo(x + 5, y - 3); ctx.closePath(); ctx.fill();
        });
      },
      readout: function (x, y) {
        var lane = Math.round(y), m = cv.map(), tol = (cv.view.x1 - cv.view.x0) * 6 / m.pw, out = [{ text: 't = ' + fmt(x) + ' s · ' + (tl.lanes[lane] || '') }];
        tl.bars.forEach(function (b) { if (b.lane === lane && x >= b.t0 - tol && x <= b.t1 + tol) out.push({ text: b.label + ': [' + fmt(b.t0) + ', ' + fmt(b.t1) + '] s', color: KIND[b.kind] }); });
        tl.marks.forEach(function (k) { if (k.lane === lane && Math.abs(k.t - x) <= tol) out.push({ text: k.label + ' at ' + fmt(k.t) + ' s' }); });
        return { at: x, lines: out };
      }
    });
    var legend = el('div', 'legend inline');
    [['fault', 'fault (scenario, soak)'], ['down', 'link down'], ['outage', 'node or follower out']].forEach(function (k) {
      var item = el('span', 'item static'), sw = el('span', 'key band'); sw.style.background = alpha(KIND[k[0]], 0.55);
      item.appendChild(sw); item.appendChild(document.createTextNode(k[1])); legend.appendChild(item);
    });
    var it = el('span', 'item static', '▲ start, restart, hold, exit (red: failed), recovered (green)'); legend.appendChild(it);
    host.appendChild(legend);
    cv.draw();
    return cv;
  }

  var figs = document.getElementById('figs'), plotted = [], canvases = [];
  if (!D.figures.length) figs.appendChild(el('p', 'note', 'No figures: the run has no trajectories (see the notes above).'));
  D.figures.forEach(function (f) { var p = figure(figs, f); plotted.push(p); canvases.push(p.canvas); });
  var tcv = timeline(document.getElementById('lanes'), D.timeline);
  if (tcv) canvases.push(tcv);
  // for a test driving the page: each plot's canvas (its view, element and readout) by id
  var byId = { timeline: tcv };
  plotted.forEach(function (p) { byId[p.id] = p.canvas; });
  window.__report = { canvases: byId };
  window.addEventListener('resize', function () { canvases.forEach(function (c) { c.draw(); }); });
  document.getElementById('plotted').textContent = JSON.stringify({
    rows: T.length,
    figures: plotted.map(function (p) { return { id: p.id, lines: p.lines, spans: p.spans }; }),
    timeline: { lanes: D.timeline.lanes, bars: D.timeline.bars.length, marks: D.timeline.marks.length }
  });
  document.body.setAttribute('data-ready', '1');
})();
