// The playground: edit a scene, render it with POST /render, convert colors with POST /convert.
"use strict";

const $ = (id) => document.getElementById(id);
const SOURCES = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "wavelength"];
const TARGETS = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "dominant"];

function options(select, names, chosen) {
  for (const name of names) select.add(new Option(name, name, false, name === chosen));
}

async function loadExamples() {
  const examples = await (await fetch("/examples")).json();
  options($("example"), Object.keys(examples), "spheres_colored_lights");
  const show = () => { $("scene").value = JSON.stringify(examples[$("example").value], null, 2); };
  $("example").addEventListener("change", show);
  show();
}

function asDataUrl(blob) {
  return new Promise((resolve) => {
    const reader = new FileReader();
    reader.onload = () => resolve(reader.result);
    reader.readAsDataURL(blob);
  });
}

async function render() {
  $("render-error").textContent = "";
  $("render").disabled = true;
  try {
    const response = await fetch("/render", {method: "POST", headers: {"Content-Type": "application/json"},
                                             body: $("scene").value});
    if (!response.ok) {
      const problem = await response.json();
      $("render-error").textContent = `${response.status}: ${problem.message}`;
      return;
    }
    $("image").src = await asDataUrl(await response.blob());
    const stats = JSON.parse(response.headers.get("X-Zraster-Stats"));
    $("stats").textContent = Object.entries(stats).map(([k, v]) => `${k}: ${v}`).join("\n");
    $("image").dataset.rendered = $("example").value;
  } finally {
    $("render").disabled = false;
  }
}

async function convert() {
  const numbers = $("values").value.trim().split(/[\s,]+/).map(Number);
  const response = await fetch("/convert", {method: "POST", headers: {"Content-Type": "application/json"},
                                            body: JSON.stringify({from: $("from").value, to: $("to").value,
                                                                  values: [numbers]})});
  const answer = await response.json();
  $("converted").textContent = response.ok ? answer.values[0].map((x) => +x.toFixed(6)).join(" ")
                                           : `${response.status}: ${answer.message}`;
}

options($("from"), SOURCES, "rgb");
options($("to"), TARGETS, "yiq");
$("render").addEventListener("click", render);
$("convert").addEventListener("click", convert);
fetch("/version").then((r) => r.json()).then((v) => { $("version").textContent = `zraster ${v.package}, core ${v.core}`; });
loadExamples();
