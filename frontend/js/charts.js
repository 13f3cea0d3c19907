// Time-series charts (uPlot): x is seconds shown as mm:ss, every axis is labelled with its
// unit. A chart sizes itself to its container and redraws at most once per animation frame,
// so a 10 Hz stream does not make the page do 10 layouts a second per chart.

import uPlot from "../vendor/uplot/uPlot.esm.js";
import { mmss } from "./format.js";

/**
 * @param {HTMLElement} el container (its width is used; height fixed)
 * @param {object} o
 * @param {string} o.xLabel
 * @param {string} o.yLabel axis label with unit, e.g. "SoC (%)"
 * @param {{label:string, stroke:string, dash?:number[], width?:number, fill?:string, spanGaps?:boolean}[]} o.series
 *   (spanGaps: draw a line across the nulls of a series sampled at other times than x)
 * @param {[number, number][]} [o.bands] pairs of series indices (1-based, as uPlot) to fill between
 * @param {(v:number)=>string} [o.yFormat] tick and legend text of a y value
 * @param {(v:number)=>string} [o.xFormat]
 * @param {number} [o.maxPoints] keep only the last N points (live charts)
 */
export class TimeChart {
  constructor(el, o) {
    this.el = el;
    this.maxPoints = o.maxPoints ?? 5000;
    this.data = [[], ...o.series.map(() => [])];
    const yFmt = o.yFormat ?? ((v) => String(v));
    const xFmt = o.xFormat ?? mmss;
    const opts = {
      width: Math.max(200, el.clientWidth),
      height: o.height ?? 200,
      scales: { x: { time: false }, y: o.yRange ? { range: o.yRange } : {} },
      legend: { live: false },
      cursor: { drag: { x: true, y: false } },
      series: [
        { label: o.xLabel ?? "time (mm:ss)", value: (u, v) => (v == null ? "—" : xFmt(v)) },
        ...o.series.map((s) => ({
          label: s.label, stroke: s.stroke, width: s.width ?? 2, dash: s.dash, fill: s.fill,
          spanGaps: s.spanGaps ?? false, points: { show: s.points ?? false }, value: (u, v) => (v == null ? "—" : yFmt(v)),
        })),
      ],
      bands: (o.bands ?? []).map(([hi, lo]) => ({ series: [hi, lo], fill: o.bandFill ?? "rgba(36,87,197,0.12)" })),
      axes: [
        { label: o.xLabel ?? "time (mm:ss)", values: (u, splits) => splits.map(xFmt), size: 40 },
        { label: o.yLabel, values: (u, splits) => splits.map(yFmt), size: 62 },
      ],
    };
    this.plot = new uPlot(opts, this.data, el);
    this.pending = false;
    new ResizeObserver(() => {
      const w = Math.max(200, el.clientWidth);
      if (Math.abs(w - this.plot.width) > 2) this.plot.setSize({ width: w, height: this.plot.height });
    }).observe(el);
  }

  /** Append one x and one value per series (null for a gap). */
  push(x, values) {
    if (this.data[0].length && x < this.data[0][this.data[0].length - 1]) this.clear(); // a new flight
    this.data[0].push(x);
    values.forEach((v, i) => this.data[i + 1].push(Number.isFinite(v) ? v : null));
    if (this.data[0].length > this.maxPoints) this.data.forEach((a) => a.shift());
    this.schedule();
  }

  /** Replace all data: xs and one array per series. */
  set(xs, columns) {
    this.data = [xs.slice(), ...columns.map((c) => c.map((v) => (Number.isFinite(v) ? v : null)))];
    this.plot.setData(this.data);
    this.el.dataset.points = String(this.data[0].length);
  }

  clear() {
    this.data = this.data.map(() => []);
    this.plot.setData(this.data);
  }

  get length() {
    return this.data[0].length;
  }

  schedule() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.plot.setData(this.data);
      this.el.dataset.points = String(this.data[0].length);
    });
  }
}

export const pctFormat = (v) => `${(v * 100).toFixed(0)} %`;
export const wattFormat = (v) => `${v.toFixed(0)} W`;
export const kJFormat = (v) => `${(v / 1000).toFixed(1)} kJ`;

/** SoC axis: from 0 (a charge below empty is not drawn: the report says "empty before item
 * N" instead) to 100 %, widened when an estimate goes above. */
export const socRange = (u, min, max) => [0, Math.max(1, max ?? 1)];
