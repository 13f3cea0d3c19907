// Go/no-go colour of an estimate: one function for the fleet cards, the vehicle banner and the
// pre-flight report, so the thresholds are stated once (and shown on the page).
//
// RED   ("NO-GO")   the server's verdict is NO-GO or infeasible, or t_m < 0 s, or the EKF SoC is at or
//                   below SoC_min.
// AMBER ("CAUTION") the server says CAUTION or UNKNOWN; or feasible, but t_m < AMBER_MARGIN_S, or the pessimistic edge of the t_m band
//                   is below 0 s, or SoC is within AMBER_SOC_ABOVE_MIN of SoC_min, or the link
//                   is not live (a stale estimate is never shown as GO), or the estimator says
//                   it is degraded.
// GREEN ("GO")      feasible with none of the above.
// GREY  ("NO DATA") no estimate yet.
// GREY  ("LANDED")  the server says the vehicle has landed: nothing is ahead.
// Erring safe: any missing figure the rule needs counts against GO, never for it.

import { isNum, mmss, pct } from "./format.js";

export const AMBER_MARGIN_S = 60;

/** What an estimate's ``phase`` means, in words for the cards and the banner. */
export const PHASE_TEXT = {
  "pre-flight": "on the ground: pre-flight check",
  "hand-over": "taking off: held at the pre-flight check",
  "in flight": "in flight",
  landed: "landed",
};
export const AMBER_SOC_ABOVE_MIN = 0.05;

export const THRESHOLDS_TEXT =
  `red: server NO-GO, infeasible, t_m < 0 s or SoC ≤ SoC_min; amber: t_m < ${mmss(AMBER_MARGIN_S)} (${AMBER_MARGIN_S} s), ` +
  `t_m band below 0 s, SoC within ${pct(AMBER_SOC_ABOVE_MIN, 0)} of SoC_min, server CAUTION/UNKNOWN, link not live, or degraded estimate; green otherwise`;

/**
 * @param {object|null} e an estimate or an evaluation report: feasible, flight_time_margin_s,
 *   flight_time_margin_band_s?, soc_ekf?, soc_min?, link?, degraded?, reason?
 * @param {{live?: boolean}} opts live: the estimate comes from a vehicle link (link must be "live")
 * @returns {{level: "go"|"amber"|"red"|"none", word: string, reasons: string[]}}
 */
export function classify(e, { live = false } = {}) {
  if (!e) return { level: "none", word: "NO DATA", reasons: ["no estimate yet"] };
  if (e.verdict === "LANDED") return { level: "none", word: "LANDED", reasons: [e.reason || "landed"] };
  const red = [];
  const amber = [];
  const tm = e.flight_time_margin_s;
  const band = e.flight_time_margin_band_s;
  // The server's own verdict (live estimates carry one): this page may only make it stricter.
  if (e.verdict === "NO-GO") red.push(e.reason || "the server says NO-GO");
  else if (e.verdict === "CAUTION") amber.push(e.reason || "the server says CAUTION");
  else if (e.verdict === "UNKNOWN" && !isNum(tm)) return { level: "none", word: "NO DATA", reasons: [e.reason || "no estimate yet"] };
  else if (e.verdict === "UNKNOWN") amber.push(e.reason || "the server cannot give a verdict now");
  if (e.feasible === false && e.verdict !== "NO-GO") red.push(e.reason || "the mission ahead does not fit the battery");
  else if (typeof e.feasible !== "boolean") amber.push("no verdict in the estimate");
  if (isNum(tm) && tm < 0) red.push(`flight-time margin ${mmss(tm)} is negative`);
  if (isNum(e.soc_ekf) && isNum(e.soc_min) && e.soc_ekf <= e.soc_min) {
    red.push(`SoC ${pct(e.soc_ekf)} is at or below SoC_min ${pct(e.soc_min)}`);
  }
  if (!isNum(tm)) amber.push("no flight-time margin");
  else if (tm >= 0 && tm < AMBER_MARGIN_S) amber.push(`flight-time margin ${mmss(tm)} is under ${mmss(AMBER_MARGIN_S)}`);
  if (Array.isArray(band) && isNum(band[0]) && band[0] < 0 && !(isNum(tm) && tm < 0)) {
    amber.push(`the pessimistic edge of the margin band is ${mmss(band[0])}`);
  }
  if (isNum(e.soc_ekf) && isNum(e.soc_min) && e.soc_ekf > e.soc_min && e.soc_ekf - e.soc_min < AMBER_SOC_ABOVE_MIN) {
    amber.push(`SoC ${pct(e.soc_ekf)} is within ${pct(AMBER_SOC_ABOVE_MIN, 0)} of SoC_min`);
  }
  if (live && e.link !== "live") amber.push(`link ${e.link || "unknown"}: the estimate is not current`);
  if (e.degraded) amber.push(`estimate degraded: ${typeof e.degraded === "string" ? e.degraded : "gaps or invalid samples predicted through"}`);
  if (red.length) return { level: "red", word: "NO-GO", reasons: [...red, ...amber] };
  if (amber.length) return { level: "amber", word: "CAUTION", reasons: amber };
  return { level: "go", word: "GO", reasons: [e.reason || "feasible"] };
}

/** A stable sort key: worst first. */
export function severity(level) {
  return { red: 0, amber: 1, none: 2, go: 3 }[level] ?? 2;
}
