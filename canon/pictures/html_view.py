"""A self-contained HTML page that shows a map between two shapes in 3D (rotatable, no network
access, no library): both shapes' vertices and faces inline as base64, the target coloured by
its coordinates and the source by the colours pulled back through ``map_xy`` (n_x,),
x_i -> y_{map_xy[i]} (:func:`write_html`). NumPy only."""
from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from data_tools.cache import atomic_write_bytes

from ..matching.inputs import Input
from .plots import _TO_DISPLAY, coordinate_colors
from .render import _picture_subset


_HTML = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
html,body{margin:0;height:100%;overflow:hidden}
body{font:13px sans-serif;background:#fff;color:#222;display:flex;flex-direction:column}
#bar{padding:6px 10px;border-bottom:1px solid #ddd;flex:none}
#view{display:flex;flex:1;min-height:0}
canvas{flex:1;min-width:0;height:100%;display:block;touch-action:none}
</style></head><body>
<div id="bar">__TITLE__ &mdash; drag to rotate (both shapes together), wheel to zoom,
double-click to reset. Left: source, colours pulled back through the map; right: target.</div>
<div id="view"><canvas id="c0"></canvas><canvas id="c1"></canvas></div>
<script>
"use strict";
const DATA = __DATA__;
function dec(b64, T){const s=atob(b64);const u=new Uint8Array(s.length);
  for(let i=0;i<s.length;i++)u[i]=s.charCodeAt(i);return new T(u.buffer);}
const shapes = DATA.shapes.map(s => ({name:s.name, label:s.label, p:dec(s.points,Float32Array),
  f:s.faces?dec(s.faces,Uint32Array):null, c:dec(s.colors,Uint8Array)}));
let yaw=0, pitch=0, zoom=1;
function draw(ci){
  const cv=document.getElementById("c"+ci), s=shapes[ci];
  const w=cv.clientWidth, h=cv.clientHeight, dpr=window.devicePixelRatio||1;
  if(cv.width!==Math.round(w*dpr)||cv.height!==Math.round(h*dpr)){cv.width=Math.round(w*dpr);cv.height=Math.round(h*dpr);}
  const g=cv.getContext("2d"); g.setTransform(dpr,0,0,dpr,0,0);
  g.fillStyle="#fff"; g.fillRect(0,0,w,h);
  const cy=Math.cos(yaw), sy=Math.sin(yaw), cp=Math.cos(pitch), sp=Math.sin(pitch);
  const n=s.p.length/3, q=new Float32Array(3*n), r3=new Float32Array(3*n), sc=0.45*Math.min(w,h)*zoom;
  for(let i=0;i<n;i++){
    const x=s.p[3*i], y=s.p[3*i+1], z=s.p[3*i+2];
    const x1=cy*x+sy*z, z1=-sy*x+cy*z;           // yaw about the vertical (y)
    const y2=cp*y-sp*z1, z2=sp*y+cp*z1;          // pitch about the horizontal
    q[3*i]=w/2+sc*x1; q[3*i+1]=h/2-sc*y2; q[3*i+2]=z2; r3[3*i]=x1; r3[3*i+1]=y2; r3[3*i+2]=z2;
  }
  if(s.f){
    const m=s.f.length/3, depth=new Float32Array(m), order=new Uint32Array(m);
    for(let t=0;t<m;t++){order[t]=t;depth[t]=q[3*s.f[3*t]+2]+q[3*s.f[3*t+1]+2]+q[3*s.f[3*t+2]+2];}
    order.sort((a,b)=>depth[a]-depth[b]);       // far (negative z) first: painter's order
    for(let k=0;k<m;k++){
      const t=order[k], a=s.f[3*t], b=s.f[3*t+1], c=s.f[3*t+2];
      const ux=r3[3*b]-r3[3*a], uy=r3[3*b+1]-r3[3*a+1], uz=r3[3*b+2]-r3[3*a+2];
      const vx=r3[3*c]-r3[3*a], vy=r3[3*c+1]-r3[3*a+1], vz=r3[3*c+2]-r3[3*a+2];
      const nx=uy*vz-uz*vy, ny=uz*vx-ux*vz, nz=ux*vy-uy*vx;
      const len=Math.hypot(nx,ny,nz)+1e-30;          // light from the viewer, a little up-left
      const shade=0.4+0.6*Math.abs(-0.3*nx+0.3*ny+0.9*nz)/(len*1.0);
      const r=(s.c[3*a]+s.c[3*b]+s.c[3*c])/3*shade, gg=(s.c[3*a+1]+s.c[3*b+1]+s.c[3*c+1])/3*shade,
            bb=(s.c[3*a+2]+s.c[3*b+2]+s.c[3*c+2])/3*shade;
      const col="rgb("+(r|0)+","+(gg|0)+","+(bb|0)+")";
      g.fillStyle=col; g.strokeStyle=col; g.lineWidth=0.5;
      g.beginPath(); g.moveTo(q[3*a],q[3*a+1]); g.lineTo(q[3*b],q[3*b+1]); g.lineTo(q[3*c],q[3*c+1]);
      g.closePath(); g.fill(); g.stroke();
    }
  } else {
    const order=new Uint32Array(n); for(let i=0;i<n;i++)order[i]=i;
    order.sort((a,b)=>q[3*a+2]-q[3*b+2]);
    const r=Math.max(1.5, 2.5*zoom);
    for(let k=0;k<n;k++){const i=order[k];
      g.fillStyle="rgb("+s.c[3*i]+","+s.c[3*i+1]+","+s.c[3*i+2]+")";
      g.fillRect(q[3*i]-r/2,q[3*i+1]-r/2,r,r);}
  }
  g.fillStyle="#222"; g.fillText(s.label+": "+s.name, 8, 16);
}
function drawAll(){draw(0);draw(1);}
let drag=null;
for(const id of ["c0","c1"]){
  const cv=document.getElementById(id);
  cv.addEventListener("pointerdown",e=>{drag=[e.clientX,e.clientY];cv.setPointerCapture(e.pointerId);});
  cv.addEventListener("pointermove",e=>{if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;
    pitch=Math.max(-1.5,Math.min(1.5,pitch+(e.clientY-drag[1])*0.01));drag=[e.clientX,e.clientY];drawAll();});
  cv.addEventListener("pointerup",()=>{drag=null;});
  cv.addEventListener("wheel",e=>{e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);drawAll();},{passive:false});
  cv.addEventListener("dblclick",()=>{yaw=0;pitch=0;zoom=1;drawAll();});
}
window.addEventListener("resize",drawAll);
drawAll();
document.title=document.title+" (drawn)";
console.log("canon view drawn: "+shapes.map(s=>s.label+" "+s.p.length/3).join(", "));
</script></body></html>
"""


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def write_html(path, x: Input, y: Input, map_xy: np.ndarray, title: str, up: str) -> Path:
    """One self-contained HTML page (no network, no library): source and target side by
    side on two canvases, the target coloured by its coordinates and the source by the
    colours pulled back through ``map_xy``, rotated together by dragging, zoomed by the
    wheel. Meshes are drawn as shaded triangles (painter's order), point clouds as dots;
    at most :data:`PICTURE_MAX` faces / points a shape."""
    # display frame: the page's vertical is its y; plots' display frame has z up, so turn
    # the world's up onto z and then z onto the page's y.
    to_page = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float) @ _TO_DISPLAY[up]
    rng = np.random.default_rng(0)
    colors_y = coordinate_colors(y.V)
    colors_x = colors_y[map_xy]
    shapes = []
    for s, colors, label in ((x, colors_x, "source"), (y, colors_y, "target")):
        idx, faces = _picture_subset(s, rng)
        q = s.V[idx] @ to_page.T
        q = q - (q.max(0) + q.min(0)) / 2
        q = q / max(float(np.abs(q).max()), 1e-12)
        shapes.append({"name": s.name, "label": label,
                       "points": _b64(q.astype("<f4")),
                       "faces": _b64(faces.astype("<u4")) if faces is not None else None,
                       "colors": _b64((np.clip(colors[idx], 0, 1) * 255).astype(np.uint8))})
    html = _HTML.replace("__TITLE__", _escape(title)).replace(
        "__DATA__", json.dumps({"shapes": shapes}))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, html.encode("utf-8"), sync=False)  # whole or not at all
    return path


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
