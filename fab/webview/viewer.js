// multilayer stack viewer: WebGL2, no libraries, no network. The page embeds everything it
// shows (layer images, lit fraction, the mesh) in the JSON block #stack-data; this script draws
// the stack as a glass block whose layers sit at their true depths, seen along parallel rays.
//
// Conventions (DESIGN 3, fab/evaluate.py): stack millimetres, x along image columns, y down the
// rows, z from the viewer into the stack; layer k's ink plane is at z_mm[k]. A view is (theta,
// phi) with theta the angle *inside* the medium; outside, Snell's law gives
// sin(theta_out) = n sin(theta). The stack is sampled as fab.evaluate.composite_stack samples it:
// the ray through front-plane point p meets layer k at p + (z_k - z_0) tan(theta) (cos phi,
// sin phi), and each layer is read at its nearest pixel. The look through the medium is
// fab.appearance.look.render_look; volumes are fab.volume.render.backlit_view.
"use strict";
(function () {
  const root = document.documentElement;
  const state = { ready: false, errors: [] };
  function fail(message) {
    state.errors.push(String(message));
    root.dataset.errors = state.errors.join(" | ");
    const box = document.getElementById("status");
    if (box) box.textContent = "error: " + state.errors.join("; ");
  }
  window.addEventListener("error", (e) => fail(e.message || e));
  window.addEventListener("unhandledrejection", (e) => fail(e.reason && e.reason.message || e.reason));
  root.dataset.state = "loading";
  root.dataset.errors = "";

  const data = JSON.parse(document.getElementById("stack-data").textContent);
  const L = data.z_mm.length;
  const deg = Math.PI / 180;
  const n = data.tile.refractive_index || 1.5;
  const thetaMax = data.theta_max_deg;
  // the outside angle at which the inside angle reaches the viewing cone (grazing at most 85 deg)
  const thetaOutMax = Math.min(85, Math.asin(Math.min(1, n * Math.sin(thetaMax * deg))) / deg);
  const spacing = L > 1 ? (data.z_mm[L - 1] - data.z_mm[0]) / (L - 1) : 0;
  const depth = data.z_mm[L - 1] - data.z_mm[0] + spacing;
  const tileW = data.width * data.pitch_mm, tileH = data.height * data.pitch_mm;

  // ---- view state, from the URL hash (#theta=30&phi=90&mode=look ...) ----------------------
  const view = { thetaIn: 0, phi: 0, mode: data.kind === "volume" ? "backlit" : "look", mesh: false,
                 overlay: false, layer: -1, face: false, ui: true, zoom: 1 };
  function clampView() {
    view.thetaIn = Math.max(0, Math.min(thetaMax, view.thetaIn));
    view.phi = ((view.phi % 360) + 360) % 360;
    view.zoom = Math.max(0.25, Math.min(16, view.zoom));
    if (view.layer >= L) view.layer = -1;
  }
  function thetaOut() {
    return Math.asin(Math.min(1, n * Math.sin(view.thetaIn * deg))) / deg;
  }
  function readHash() {
    const h = new URLSearchParams(location.hash.replace(/^#/, ""));
    const num = (k, d) => (h.has(k) && isFinite(parseFloat(h.get(k))) ? parseFloat(h.get(k)) : d);
    if (h.has("theta_out")) {
      const s = Math.sin(Math.min(89.9, num("theta_out", 0)) * deg) / n;
      view.thetaIn = Math.asin(Math.min(1, s)) / deg;
    } else view.thetaIn = num("theta", view.thetaIn);
    view.phi = num("phi", view.phi);
    if (h.has("mode")) view.mode = h.get("mode");
    view.mesh = h.has("mesh") ? h.get("mesh") : false;
    view.overlay = h.get("overlay") === "1";
    view.layer = Math.round(num("layer", -1));
    view.face = h.get("face") === "1";
    view.ui = h.get("ui") !== "0";
    view.zoom = num("zoom", 1);
    clampView();
  }

  // ---- WebGL setup -------------------------------------------------------------------------
  const canvas = document.getElementById("view");
  const gl = canvas.getContext("webgl2", { preserveDrawingBuffer: true, antialias: false,
                                           premultipliedAlpha: false });
  if (!gl) { fail("this browser has no WebGL2"); return; }
  gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
  gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);

  function shader(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  function program(vs, fs) {
    const p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    const u = {};
    const count = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < count; i++) {
      const info = gl.getActiveUniform(p, i);
      u[info.name.replace(/\[0\]$/, "")] = gl.getUniformLocation(p, info.name);
    }
    return { p, u };
  }

  const SRGB = `
    vec3 toLinear(vec3 c) { return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(0.04045, c)); }
    vec3 toSrgb(vec3 c) { c = clamp(c, 0.0, 1.0);
      return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c)); }`;
  const QUAD_VS = `#version 300 es
    in vec2 corner; out vec2 clip;
    void main() { clip = corner; gl_Position = vec4(corner, 0.0, 1.0); }`;

  // The stack: each fragment is a ray; find where it crosses the front face, refract, march.
  const STACK_FS = `#version 300 es
    precision highp float; precision highp int; precision highp sampler2DArray;
    in vec2 clip; out vec4 outColour;
    uniform sampler2DArray layers; uniform sampler2DArray lit;
    uniform mat3 clipToFace;           // clip (x, y, 1) -> front-plane point (mm)
    uniform vec3 rayOut;               // view direction outside, travelling into the stack
    uniform vec2 inward;               // tan(theta inside) (cos phi, sin phi)
    uniform float cosIn;
    uniform float zmm[64]; uniform int count; uniform int solo;
    uniform vec2 gridPx; uniform float pitch; uniform vec2 tile; uniform float depth;
    uniform int mode;                  // 0 look, 1 printed, 2 backlit (volumes), 3 coverage
    uniform vec3 medT[65], medA[65];   // per layer (64: behind the stack): K -> K medT + medA
    uniform vec3 light, background;
    uniform float checker;
    ${SRGB}
    vec3 room(vec2 frag) {             // what is around the block: a neutral grey
      return vec3(0.16, 0.17, 0.19);
    }
    bool sideHit(vec2 p) {             // does the ray from p (on z = 0) along rayOut meet a side?
      vec3 o = vec3(p, 0.0), d = rayOut;
      vec3 lo = vec3(0.0), hi = vec3(tile, depth);
      vec3 inv = 1.0 / max(abs(d), vec3(1e-9)) * sign(d + 1e-12);
      vec3 t0 = (lo - o) * inv, t1 = (hi - o) * inv;
      vec3 tn = min(t0, t1), tf = max(t0, t1);
      float a = max(max(tn.x, tn.y), tn.z), b = min(min(tf.x, tf.y), tf.z);
      return b > max(a, 0.0);
    }
    void main() {
      vec2 p = (clipToFace * vec3(clip, 1.0)).xy;
      bool inside = p.x >= 0.0 && p.y >= 0.0 && p.x < tile.x && p.y < tile.y;
      if (!inside) {
        vec3 c = room(gl_FragCoord.xy);
        if (mode != 3 && sideHit(p)) c = mix(c, vec3(0.70, 0.80, 0.84), 0.22);
        outColour = vec4(mode == 3 ? vec3(0.0) : c, 1.0);
        return;
      }
      vec3 acc = vec3(0.0); float cover = 0.0; vec3 trans = vec3(1.0);
      float invCos = 1.0 / cosIn;
      for (int k = 0; k < 64; k++) {
        if (k >= count) break;
        if (solo >= 0 && k != solo) continue;
        vec2 q = p + (zmm[k] - zmm[0]) * inward;
        ivec2 px = ivec2(floor(q / pitch));
        if (px.x < 0 || px.y < 0 || px.x >= int(gridPx.x) || px.y >= int(gridPx.y)) continue;
        vec4 t = texelFetch(layers, ivec3(px, k), 0);
        if (mode == 2) {               // backlit filter: t = 1 - alpha (1 - rgb), sRGB encoded
          vec3 T = toLinear(1.0 - t.a * (1.0 - t.rgb));
          trans *= pow(max(T, vec3(1e-6)), vec3(invCos));
          continue;
        }
        float a = t.a * (1.0 - cover);
        if (a <= 0.0) continue;
        vec3 seen = t.rgb;
        if (mode == 0) {
          float e = texture(lit, vec3((vec2(px) + 0.5) / gridPx, float(k))).r;
          seen = light * (toLinear(t.rgb) * e * medT[k] + medA[k]);
        }
        acc += a * seen; cover += a;
        if (cover > 0.9995) break;
      }
      if (mode == 3) { outColour = vec4(vec3(cover), 1.0); return; }
      if (mode == 2) { outColour = vec4(toSrgb(trans), 1.0); return; }
      if (mode == 0) {
        acc += (1.0 - cover) * light * (background * medT[64] + medA[64]);
        outColour = vec4(toSrgb(acc), 1.0);
        return;
      }
      // printed colours as they are, over a checkerboard so that see-through parts show
      vec2 sq = floor(gl_FragCoord.xy / checker);
      float g = mod(sq.x + sq.y, 2.0) < 0.5 ? 0.42 : 0.58;
      outColour = vec4(acc + (1.0 - cover) * vec3(g), 1.0);
    }`;

  // The mesh along the same rays: a vertex X shows where its ray crossed the front plane.
  const MESH_VS = `#version 300 es
    in vec3 position; in vec3 tint; in vec2 uv;
    out vec3 vTint; out vec2 vUv;
    uniform mat3 faceToClip; uniform vec2 inward; uniform vec2 zRange; uniform float z0;
    void main() {
      vec2 p = position.xy - (position.z - z0) * inward;
      vec3 c = faceToClip * vec3(p, 1.0);
      float d = (position.z - zRange.x) / max(zRange.y - zRange.x, 1e-6);
      vTint = tint; vUv = uv;
      gl_Position = vec4(c.xy, d * 2.0 - 1.0, 1.0);
    }`;
  const MESH_FS = `#version 300 es
    precision highp float;
    in vec3 vTint; in vec2 vUv; out vec4 outColour;
    uniform sampler2D albedo; uniform int textured; uniform vec3 factor; uniform int coverageOnly;
    ${SRGB}
    void main() {
      if (coverageOnly == 1) { outColour = vec4(1.0); return; }
      vec3 c = vTint * factor;
      if (textured == 1) c *= texture(albedo, vec2(vUv.x, 1.0 - vUv.y)).rgb;
      outColour = vec4(toSrgb(c), 1.0);
    }`;

  // Cracks (red: the mesh covers, the stack does not) and ghosts (blue: the stack covers
  // outside the mesh), with the silhouette band of DESIGN 5, over the dimmed stack.
  const OVERLAY_FS = `#version 300 es
    precision highp float;
    in vec2 clip; out vec4 outColour;
    uniform sampler2D stackCover; uniform sampler2D meshCover; uniform sampler2D shown;
    uniform int band; uniform vec2 size;
    void main() {
      vec2 uv = clip * 0.5 + 0.5;
      float s = texture(stackCover, uv).r, m = texture(meshCover, uv).r;
      bool eroded = m > 0.5, dilated = m > 0.5;
      for (int dy = -band; dy <= band; dy++) for (int dx = -band; dx <= band; dx++) {
        if (dx * dx + dy * dy > band * band) continue;
        float mm = texture(meshCover, uv + vec2(dx, dy) / size).r;
        eroded = eroded && mm > 0.5; dilated = dilated || mm > 0.5;
      }
      vec3 base = texture(shown, uv).rgb * 0.35;
      if (eroded && s < 0.5) base = vec3(1.0, 0.0, 0.0);
      if (s >= 0.5 && !dilated) base = vec3(0.1, 0.35, 1.0);
      outColour = vec4(base, 1.0);
    }`;

  let progStack, progMesh, progOverlay;
  try {
    progStack = program(QUAD_VS, STACK_FS);
    progMesh = program(MESH_VS, MESH_FS);
    progOverlay = program(QUAD_VS, OVERLAY_FS);
  } catch (e) { fail(e.message); return; }
  const quad = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, quad);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 1, -1, -1, 1, 1, 1]), gl.STATIC_DRAW);

  // Every image is an <img> in the document, so that the window's load event waits for all of
  // them to be decoded; everything after that is synchronous (and so a headless browser that
  // dumps the page after its load event sees the finished view).
  const hidden = document.createElement("div");
  hidden.style.display = "none";
  document.body.appendChild(hidden);
  function loadImage(src) {
    const img = document.createElement("img");
    img.src = src;
    hidden.appendChild(img);
    return img;
  }
  function arrayTexture(images, w, h, internal, format, filter) {
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, tex);
    gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, internal, w, h, images.length, 0, format, gl.UNSIGNED_BYTE, null);
    images.forEach((img, k) => gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, k, w, h, 1, format,
                                                gl.UNSIGNED_BYTE, img));
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return tex;
  }
  function bytes(b64) {
    const s = atob(b64), out = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }

  let layerTex = null, litTex = null, mesh = null;
  const images = { layers: data.layers.map(loadImage), lit: data.lit ? data.lit.map(loadImage) : null,
                   textures: data.mesh ? data.mesh.groups.map((g) => (g.texture ? loadImage(g.texture) : null)) : [] };
  function load() {
    root.dataset.step = "layers";
    layerTex = arrayTexture(images.layers, data.width, data.height, gl.RGBA8, gl.RGBA, gl.NEAREST);
    root.dataset.step = "lit";
    if (images.lit) {
      litTex = arrayTexture(images.lit, data.lit_size[1], data.lit_size[0], gl.R8, gl.RED, gl.LINEAR);
    } else {
      const ones = new Uint8Array(L).fill(255);
      litTex = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D_ARRAY, litTex);
      gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.R8, 1, 1, L, 0, gl.RED, gl.UNSIGNED_BYTE, ones);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    }
    root.dataset.step = "mesh";
    if (data.mesh) mesh = loadMesh(data.mesh, images.textures);
    root.dataset.step = "drawn";
  }
  function loadMesh(m, textures) {
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    function attribute(name, array, size) {
      const buf = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, buf);
      gl.bufferData(gl.ARRAY_BUFFER, array, gl.STATIC_DRAW);
      const loc = gl.getAttribLocation(progMesh.p, name);
      if (loc < 0) return;
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
    }
    const pos = new Float32Array(bytes(m.positions).buffer);
    attribute("position", pos, 3);
    attribute("tint", new Float32Array(bytes(m.tints).buffer), 3);
    attribute("uv", new Float32Array(bytes(m.uvs).buffer), 2);
    gl.bindVertexArray(null);
    const groups = m.groups.map((g, i) => {
      let tex = null;
      if (textures[i]) {
        tex = gl.createTexture();
        gl.bindTexture(gl.TEXTURE_2D, tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.SRGB8_ALPHA8, gl.RGBA, gl.UNSIGNED_BYTE, textures[i]);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.REPEAT);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.REPEAT);
      }
      return { first: g.first, count: g.count, factor: g.factor, tex };
    });
    let zlo = Infinity, zhi = -Infinity;
    for (let i = 2; i < pos.length; i += 3) { zlo = Math.min(zlo, pos[i]); zhi = Math.max(zhi, pos[i]); }
    return { vao, groups, zRange: [zlo - 1, zhi + 1] };
  }

  // ---- camera: front-plane millimetres <-> clip space ---------------------------------------
  function directions() {
    const ti = view.thetaIn * deg, ph = view.phi * deg, to = thetaOut() * deg;
    return { inward: [Math.tan(ti) * Math.cos(ph), Math.tan(ti) * Math.sin(ph)], cosIn: Math.cos(ti),
             rayOut: [Math.sin(to) * Math.cos(ph), Math.sin(to) * Math.sin(ph), Math.cos(to)] };
  }
  // faceToClip for a viewport of w x h CSS px: face-on (the preview's projection, one stack
  // pixel per screen pixel at zoom 1) or the orthographic camera along the outside direction.
  function faceToClip(dir, w, h) {
    if (view.face) {
      const sx = 2 / tileW * view.zoom * (data.width / w), sy = 2 / tileH * view.zoom * (data.height / h);
      const cx = tileW / 2, cy = tileH / 2;
      // column-major mat3: x' = sx (x - cx), y' = -sy (y - cy)
      return [sx, 0, 0, 0, -sy, 0, -sx * cx, sy * cy, 1];
    }
    const f = dir.rayOut, u0 = [0, -1, 0];
    let r = [f[1] * u0[2] - f[2] * u0[1], f[2] * u0[0] - f[0] * u0[2], f[0] * u0[1] - f[1] * u0[0]];
    const rl = Math.hypot(r[0], r[1], r[2]);
    r = r.map((v) => v / rl);
    const up = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    const span = 1.25 * Math.max(tileW, tileH, depth) / view.zoom;   // mm across the shorter side
    const unit = 2 / span, aspect = w / h;
    const kx = unit / Math.max(aspect, 1), ky = unit * Math.min(aspect, 1);
    const c = [tileW / 2, tileH / 2, depth / 2];
    // screen = ((X - c) . r, (X - c) . up) for X = (x, y, 0)
    const ox = -(c[0] * r[0] + c[1] * r[1] + c[2] * r[2]), oy = -(c[0] * up[0] + c[1] * up[1] + c[2] * up[2]);
    return [kx * r[0], ky * up[0], 0, kx * r[1], ky * up[1], 0, kx * ox, ky * oy, 1];
  }
  function invert3(m) {
    // m is column-major: M = [[m0, m3, m6], [m1, m4, m7], [m2, m5, m8]]
    const a = m[0], b = m[3], c = m[6], d = m[1], e = m[4], f = m[7], g = m[2], h = m[5], i = m[8];
    const A = e * i - f * h, B = c * h - b * i, C = b * f - c * e;
    const D = f * g - d * i, E = a * i - c * g, F = c * d - a * f;
    const G = d * h - e * g, H = b * g - a * h, I = a * e - b * d;
    const det = a * A + b * D + c * G;
    // inverse rows (A B C), (D E F), (G H I) / det, returned column-major
    return [A / det, D / det, G / det, B / det, E / det, H / det, C / det, F / det, I / det];
  }

  // ---- the medium: fab.appearance.look.medium_terms ------------------------------------------
  // A colour K at depth d behind the front ink plane, seen at theta inside the medium, looks like
  // K tr + air: straight on exp(-sigma d) and A (1 - exp(-beta d)), scaled at an angle by the
  // tile's oblique law (its faces' Fresnel, bilinear in its table and held at its ends), or
  // without one along the longer path d / cos(theta).
  function lawFactors(law, d, theta) {
    function locate(grid, x) {
      x = Math.min(Math.max(x, grid[0]), grid[grid.length - 1]);
      let i = 0;
      while (i < grid.length - 2 && grid[i + 1] <= x) i++;
      return [i, (x - grid[i]) / (grid[i + 1] - grid[i])];
    }
    const [i, u] = locate(law.theta_deg, Math.abs(theta)), [j, v] = locate(law.depth_mm, d);
    const lerp = (t) => (1 - u) * ((1 - v) * t[i][j] + v * t[i][j + 1]) + u * ((1 - v) * t[i + 1][j] + v * t[i + 1][j + 1]);
    return [lerp(law.transmit_ratio), lerp(law.veil_ratio)];
  }
  function mediumTerms(air, d, theta) {
    if (!air) return [[1, 1, 1], [0, 0, 0]];
    let path = d, tf = 1, vf = 1;
    if (air.oblique) [tf, vf] = lawFactors(air.oblique, d, theta);
    else path = d / Math.cos(theta * deg);
    return [[0, 1, 2].map((c) => Math.exp(-air.sigma_per_mm[c] * path) * tf),
            [0, 1, 2].map((c) => air.A[c] * (1 - Math.exp(-air.beta_per_mm[c] * path)) * vf)];
  }

  // ---- drawing -------------------------------------------------------------------------------
  const modes = { look: 0, printed: 1, backlit: 2, coverage: 3 };
  function drawStack(dir, m, w, h, coverage) {
    const s = progStack;
    gl.useProgram(s.p);
    gl.disable(gl.DEPTH_TEST);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D_ARRAY, layerTex); gl.uniform1i(s.u.layers, 0);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D_ARRAY, litTex); gl.uniform1i(s.u.lit, 1);
    gl.uniformMatrix3fv(s.u.clipToFace, false, invert3(m));
    gl.uniform3fv(s.u.rayOut, dir.rayOut);
    gl.uniform2fv(s.u.inward, dir.inward);
    gl.uniform1f(s.u.cosIn, dir.cosIn);
    gl.uniform1fv(s.u.zmm, new Float32Array(64).fill(0).map((v, i) => (i < L ? data.z_mm[i] : 0)));
    gl.uniform1i(s.u.count, L);
    gl.uniform1i(s.u.solo, view.layer);
    gl.uniform2f(s.u.gridPx, data.width, data.height);
    gl.uniform1f(s.u.pitch, data.pitch_mm);
    gl.uniform2f(s.u.tile, tileW, tileH);
    gl.uniform1f(s.u.depth, depth);
    let mode = modes[view.mode] !== undefined ? modes[view.mode] : 0;
    if (data.kind === "volume" && mode !== 3) mode = 2;
    gl.uniform1i(s.u.mode, coverage ? 3 : mode);
    const medT = new Float32Array(65 * 3).fill(1), medA = new Float32Array(65 * 3).fill(0);
    const spacing = L > 1 ? (data.z_mm[L - 1] - data.z_mm[0]) / (L - 1) : 0;
    for (let k = 0; k <= 64; k++) {
      if (k >= L && k < 64) continue;
      const d = k === 64 ? data.z_mm[L - 1] - data.z_mm[0] + spacing : data.z_mm[k] - data.z_mm[0];
      const [tr, air] = mediumTerms(data.airlight, d, view.thetaIn);
      medT.set(tr, 3 * k); medA.set(air, 3 * k);
    }
    gl.uniform3fv(s.u.medT, medT);
    gl.uniform3fv(s.u.medA, medA);
    gl.uniform3fv(s.u.light, data.light);
    gl.uniform3fv(s.u.background, data.background);
    gl.uniform1f(s.u.checker, 8);
    const loc = gl.getAttribLocation(s.p, "corner");
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
  }
  function drawMesh(dir, m, coverage) {
    const s = progMesh;
    gl.useProgram(s.p);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    gl.clear(gl.DEPTH_BUFFER_BIT);
    gl.uniformMatrix3fv(s.u.faceToClip, false, m);
    gl.uniform2fv(s.u.inward, dir.inward);
    gl.uniform2fv(s.u.zRange, mesh.zRange);
    gl.uniform1f(s.u.z0, data.z_mm[0]);
    gl.uniform1i(s.u.coverageOnly, coverage ? 1 : 0);
    gl.bindVertexArray(mesh.vao);
    for (const g of mesh.groups) {
      gl.uniform3fv(s.u.factor, g.factor);
      gl.uniform1i(s.u.textured, g.tex ? 1 : 0);
      gl.activeTexture(gl.TEXTURE2);
      gl.bindTexture(gl.TEXTURE_2D, g.tex);
      gl.uniform1i(s.u.albedo, 2);
      gl.drawArrays(gl.TRIANGLES, g.first, g.count);
    }
    gl.bindVertexArray(null);
    gl.disable(gl.DEPTH_TEST);
  }
  function target(w, h, depthBuffer) {
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, w, h, 0, gl.RGBA, gl.UNSIGNED_BYTE, null);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    const fb = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
    if (depthBuffer) {
      const rb = gl.createRenderbuffer();
      gl.bindRenderbuffer(gl.RENDERBUFFER, rb);
      gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, w, h);
      gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, rb);
    }
    return { tex, fb, free() { gl.deleteFramebuffer(fb); gl.deleteTexture(tex); } };
  }
  function bandPx(pxPerStackPx) {
    const d = spacing / data.pitch_mm;
    return Math.min(16, Math.ceil(0.5 * d * Math.tan(view.thetaIn * deg) * pxPerStackPx - 1e-9));
  }
  function drawOverlay(dir, m, w, h) {
    const shown = target(w, h, false), sc = target(w, h, false), mc = target(w, h, true);
    gl.bindFramebuffer(gl.FRAMEBUFFER, shown.fb); drawStack(dir, m, w, h, false);
    gl.bindFramebuffer(gl.FRAMEBUFFER, sc.fb); drawStack(dir, m, w, h, true);
    gl.bindFramebuffer(gl.FRAMEBUFFER, mc.fb);
    gl.clearColor(0, 0, 0, 1); gl.clear(gl.COLOR_BUFFER_BIT);
    drawMesh(dir, m, true);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    const s = progOverlay;
    gl.useProgram(s.p);
    [[shown, "shown"], [sc, "stackCover"], [mc, "meshCover"]].forEach(([t, name], i) => {
      gl.activeTexture(gl.TEXTURE3 + i); gl.bindTexture(gl.TEXTURE_2D, t.tex); gl.uniform1i(s.u[name], 3 + i);
    });
    const scale = view.face ? view.zoom * w / data.width : 1;
    gl.uniform1i(s.u.band, bandPx(scale));
    gl.uniform2f(s.u.size, w, h);
    const loc = gl.getAttribLocation(s.p, "corner");
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
    [shown, sc, mc].forEach((t) => t.free());
  }

  function render() {
    if (!layerTex) return;
    const cssW = view.face ? data.width : Math.max(1, canvas.clientWidth);
    const cssH = view.face ? data.height : Math.max(1, canvas.clientHeight);
    const ratio = view.face ? 1 : (window.devicePixelRatio || 1);
    canvas.width = Math.round(cssW * ratio); canvas.height = Math.round(cssH * ratio);
    if (view.face) { canvas.style.width = cssW + "px"; canvas.style.height = cssH + "px"; }
    const dir = directions();
    const beside = view.mesh && mesh && view.mesh !== "only";
    const panes = beside ? 2 : 1;
    const w = Math.floor(canvas.width / panes), h = canvas.height;
    const m = faceToClip(dir, w, h);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.16, 0.17, 0.19, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.viewport(0, 0, w, h);
    if (view.mesh === "only" && mesh) {
      gl.clearColor(0, 0, 0, 1); gl.clear(gl.COLOR_BUFFER_BIT);
      drawMesh(dir, m, false);
    } else if (view.overlay && mesh) drawOverlay(dir, m, w, h);
    else drawStack(dir, m, w, h, false);
    if (beside) {
      gl.viewport(w, 0, w, h);
      gl.enable(gl.SCISSOR_TEST); gl.scissor(w, 0, w, h);
      gl.clearColor(0.16, 0.17, 0.19, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.disable(gl.SCISSOR_TEST);
      drawMesh(dir, m, false);
    }
    updatePanel();
  }

  // ---- interface ----------------------------------------------------------------------------
  const panel = document.getElementById("panel");
  const readout = document.getElementById("readout");
  function updatePanel() {
    panel.style.display = view.ui && !view.face ? "" : "none";
    document.body.classList.toggle("bare", !view.ui || view.face);
    readout.textContent = `inside ${view.thetaIn.toFixed(1)}\u00b0, outside ${thetaOut().toFixed(1)}\u00b0, ` +
      `phi ${view.phi.toFixed(0)}\u00b0 | ${L} layers, ${spacing.toFixed(3)} mm apart, ` +
      `cone ${thetaMax.toFixed(1)}\u00b0 inside | ${data.tile.id}` + (data.medium ? ` | ${data.medium}` : "");
    for (const el of panel.querySelectorAll("[data-mode]")) el.classList.toggle("on", el.dataset.mode === view.mode);
    const meshBox = document.getElementById("mesh"), overlayBox = document.getElementById("overlay");
    meshBox.checked = !!view.mesh; meshBox.disabled = !mesh;
    overlayBox.checked = view.overlay; overlayBox.disabled = !mesh;
    document.getElementById("layer").value = String(view.layer);
  }
  function writeHash() {
    const h = new URLSearchParams();
    h.set("theta", view.thetaIn.toFixed(2)); h.set("phi", view.phi.toFixed(1)); h.set("mode", view.mode);
    if (view.mesh) h.set("mesh", view.mesh === "only" ? "only" : "1");
    if (view.overlay) h.set("overlay", "1");
    if (view.layer >= 0) h.set("layer", String(view.layer));
    if (view.zoom !== 1) h.set("zoom", view.zoom.toFixed(2));
    history.replaceState(null, "", "#" + h.toString());
  }
  function setup() {
    const select = document.getElementById("layer");
    for (let k = 0; k < L; k++) {
      const o = document.createElement("option");
      o.value = String(k); o.textContent = `layer ${k} (${data.z_mm[k].toFixed(1)} mm)`;
      select.appendChild(o);
    }
    select.addEventListener("change", () => { view.layer = parseInt(select.value, 10); writeHash(); render(); });
    for (const el of panel.querySelectorAll("[data-mode]")) {
      if (data.kind === "volume") el.style.display = "none";
      el.addEventListener("click", () => { view.mode = el.dataset.mode; writeHash(); render(); });
    }
    document.getElementById("mesh").addEventListener("change", (e) => { view.mesh = e.target.checked ? "1" : false; writeHash(); render(); });
    document.getElementById("overlay").addEventListener("change", (e) => { view.overlay = e.target.checked; writeHash(); render(); });
    document.getElementById("reset").addEventListener("click", () => {
      Object.assign(view, { thetaIn: 0, phi: 0, zoom: 1, layer: -1 }); writeHash(); render(); });
    document.getElementById("zoomin").addEventListener("click", () => { view.zoom *= 1.25; clampView(); writeHash(); render(); });
    document.getElementById("zoomout").addEventListener("click", () => { view.zoom /= 1.25; clampView(); writeHash(); render(); });
    // orbit: drag moves the point sin(theta_out) (cos phi, sin phi), kept inside the cone
    let last = null;
    function orbit(dx, dy) {
      const to = thetaOut() * deg;
      let x = Math.sin(to) * Math.cos(view.phi * deg), y = Math.sin(to) * Math.sin(view.phi * deg);
      x -= dx / 300; y -= dy / 300;
      let s = Math.hypot(x, y);
      const smax = Math.sin(thetaOutMax * deg);
      if (s > smax) { x *= smax / s; y *= smax / s; s = smax; }
      view.thetaIn = Math.asin(Math.min(1, s / n)) / deg;
      if (s > 1e-6) view.phi = Math.atan2(y, x) / deg;
      clampView(); writeHash(); render();
    }
    canvas.addEventListener("pointerdown", (e) => {
      last = [e.clientX, e.clientY];
      try { canvas.setPointerCapture(e.pointerId); } catch (err) { /* a synthetic pointer */ }
    });
    canvas.addEventListener("pointermove", (e) => {
      if (!last) return;
      orbit(e.clientX - last[0], e.clientY - last[1]); last = [e.clientX, e.clientY];
    });
    canvas.addEventListener("pointerup", () => { last = null; });
    canvas.addEventListener("pointercancel", () => { last = null; });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault(); view.zoom *= Math.exp(-e.deltaY / 600); clampView(); writeHash(); render();
    }, { passive: false });
    window.addEventListener("resize", render);
    window.addEventListener("hashchange", () => { readHash(); render(); });
  }

  // #selftest=drag:DX,DY drags the canvas by (DX, DY) px with real pointer events, through the
  // same listeners a mouse or a finger uses, and records the view it ends at (for tests).
  function selfTest() {
    const h = new URLSearchParams(location.hash.replace(/^#/, ""));
    const m = /^drag:(-?\d+(?:\.\d+)?),(-?\d+(?:\.\d+)?)$/.exec(h.get("selftest") || "");
    if (!m) return;
    const r = canvas.getBoundingClientRect();
    const x0 = r.left + r.width / 2, y0 = r.top + r.height / 2, dx = parseFloat(m[1]), dy = parseFloat(m[2]);
    const at = (type, x, y) => canvas.dispatchEvent(new PointerEvent(type, { clientX: x, clientY: y,
                                                                         pointerId: 7, bubbles: true }));
    at("pointerdown", x0, y0);
    for (let i = 1; i <= 10; i++) at("pointermove", x0 + dx * i / 10, y0 + dy * i / 10);
    at("pointerup", x0 + dx, y0 + dy);
    root.dataset.view = `${view.thetaIn.toFixed(3)},${view.phi.toFixed(3)},${thetaOut().toFixed(3)}`;
  }

  readHash();
  setup();
  window.addEventListener("load", () => {
    try {
      load();
      render();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));   // wait for the pixels
      state.ready = true;
      root.dataset.ms = performance.now().toFixed(0);   // from navigation start to the first view
      selfTest();
      root.dataset.state = state.errors.length ? "error" : "ready";
    } catch (e) { fail(e.message || e); root.dataset.state = "error"; }
  });
})();
