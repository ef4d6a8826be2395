// A Web Worker for the app's lambda_max readout: the same search as the desktop app's
// background thread (panel_flutter::app::worker::readout_lambda_max), off the page's thread.
// In: { controller: "lqr" | "fl", case_toml }. Out: { controller, progress: [trials, lambda] }
// after each trial, then { controller, result: { ok: [lo, hi] } | { err: "why" } }.
import init, { search_lambda_max } from "./pkg/panel_flutter_web.js";

const ready = init();

self.onmessage = async (event) => {
  await ready;
  const { controller, case_toml } = event.data;
  const result = search_lambda_max(case_toml, (trials, lambda) =>
    self.postMessage({ controller, progress: [trials, lambda] }));
  self.postMessage({ controller, result: JSON.parse(result) });
};
