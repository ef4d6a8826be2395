// A Web Worker for one of the app's background jobs (the lambda_max readout, the explorer's
// studies): the same panel_flutter::explorer::run_study as a desktop job's thread, off the
// page's thread. In: { case_toml, study_json }. Out: { progress: "<StudyProgress JSON>" } as it
// goes, then { result: "{\"ok\": <StudyResult>} | {\"err\": \"why\"}" }. The page terminates
// the worker to cancel the job.
import init, { run_study } from "./pkg/panel_flutter_web.js";

const ready = init();

self.onmessage = async (event) => {
  await ready;
  const { case_toml, study_json } = event.data;
  const result = run_study(case_toml, study_json, (progress) =>
    self.postMessage({ progress }));
  self.postMessage({ result });
};
