//! `app --bench-frames N`: the app runs as usual, with the simulation live, and measures N
//! frames once the model is built, the simulation runs and the start-up lambda_max searches
//! are done; then it closes itself and the command line prints what was measured.

use std::sync::{Arc, Mutex};

use serde::Serialize;

/// Frames skipped after the simulation goes live (shader compilation, first uploads).
pub const WARM_UP_FRAMES: usize = 10;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FrameBenchResult {
    /// Wall time from one frame to the next (one presented frame to the next), ms.
    pub median_frame_ms: f64,
    pub p95_frame_ms: f64,
    /// CPU time of the UI code per frame (eframe's `cpu_usage`), ms.
    pub median_ui_cpu_ms: f64,
    /// How far the simulation was behind its playback speed, wall-clock ms (95th percentile).
    pub p95_lag_ms: f64,
    /// CPU time of the whole process per measured frame, all threads (the UI, the simulation
    /// and a software rasteriser's threads), ms; None where the platform does not say. Less
    /// noisy than the frame time on a shared machine, and what a software rasteriser costs.
    pub process_cpu_ms_per_frame: Option<f64>,
    /// The explorer job that ran through the measured frames (`--bench-during`), if any.
    pub during: Option<String>,
    pub frames: usize,
    /// The wgpu adapter, e.g. "llvmpipe (LLVM 19.1.7, 256 bits) (Vulkan)" (in the browser, its
    /// WebGL renderer).
    pub adapter: String,
    pub width: u32,
    pub height: u32,
}

/// Collects frame times; shared with the command line through `result`.
pub struct FrameBench {
    target: usize,
    warm_up_left: usize,
    last: Option<web_time::Instant>,
    frame_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
    lag_ms: Vec<f64>,
    /// The process's CPU time when the measured frames began, s.
    cpu_at_start_s: Option<f64>,
    pub adapter: String,
    pub during: Option<String>,
    pub result: Arc<Mutex<Option<FrameBenchResult>>>,
}

/// The q-quantile of sorted values (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

impl FrameBench {
    pub fn new(frames: usize, result: Arc<Mutex<Option<FrameBenchResult>>>) -> FrameBench {
        FrameBench {
            target: frames.max(1),
            warm_up_left: WARM_UP_FRAMES,
            last: None,
            frame_ms: Vec::with_capacity(frames),
            cpu_ms: Vec::with_capacity(frames),
            lag_ms: Vec::with_capacity(frames),
            cpu_at_start_s: None,
            adapter: String::new(),
            during: None,
            result,
        }
    }

    /// Called at the start of every frame; `live`: the simulation is running (and the job of
    /// `--bench-during` too); `lag_s`: how far the simulation is behind. Returns true once
    /// enough frames are measured (the app then closes).
    pub fn frame(
        &mut self,
        live: bool,
        ui_cpu_s: Option<f64>,
        lag_s: Option<f64>,
        size: [u32; 2],
    ) -> bool {
        let now = web_time::Instant::now();
        if !live {
            self.last = Some(now);
            return false;
        }
        if self.warm_up_left > 0 {
            self.warm_up_left -= 1;
            self.last = Some(now);
            if self.warm_up_left == 0 {
                // The first measured interval starts here.
                self.cpu_at_start_s = process_cpu_s();
            }
            return false;
        }
        if let Some(last) = self.last {
            self.frame_ms.push((now - last).as_secs_f64() * 1e3);
            if let Some(cpu) = ui_cpu_s {
                self.cpu_ms.push(cpu * 1e3);
            }
            if let Some(lag) = lag_s {
                self.lag_ms.push(lag * 1e3);
            }
        }
        self.last = Some(now);
        if self.frame_ms.len() < self.target {
            return false;
        }
        self.finish(size);
        true
    }

    /// Ends the measurement with the frames so far (the job of `--bench-during` ended first).
    pub fn finish(&mut self, size: [u32; 2]) {
        let mut frames = self.frame_ms.clone();
        frames.sort_by(f64::total_cmp);
        let mut cpu = self.cpu_ms.clone();
        cpu.sort_by(f64::total_cmp);
        let mut lag = self.lag_ms.clone();
        lag.sort_by(f64::total_cmp);
        let result = FrameBenchResult {
            median_frame_ms: quantile(&frames, 0.5),
            p95_frame_ms: quantile(&frames, 0.95),
            median_ui_cpu_ms: quantile(&cpu, 0.5),
            p95_lag_ms: quantile(&lag, 0.95),
            process_cpu_ms_per_frame: self
                .cpu_at_start_s
                .zip(process_cpu_s())
                .filter(|_| !frames.is_empty())
                .map(|(start, end)| (end - start) * 1e3 / frames.len() as f64),
            during: self.during.clone(),
            frames: frames.len(),
            adapter: self.adapter.clone(),
            width: size[0],
            height: size[1],
        };
        if let Ok(mut slot) = self.result.lock() {
            *slot = Some(result);
        }
    }
}

/// User and system CPU time of this process so far, all threads, s.
#[cfg(all(unix, not(target_arch = "wasm32")))]
fn process_cpu_s() -> Option<f64> {
    // SAFETY: getrusage writes the struct it is handed and nothing else.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return None;
    }
    let seconds = |t: libc::timeval| t.tv_sec as f64 + 1e-6 * t.tv_usec as f64;
    Some(seconds(usage.ru_utime) + seconds(usage.ru_stime))
}

#[cfg(not(all(unix, not(target_arch = "wasm32"))))]
fn process_cpu_s() -> Option<f64> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 10.0);
        assert_eq!(quantile(&v, 0.95), 19.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    /// Frames before the simulation is live and the warm-up frames are not counted; the
    /// result appears after `target` measured frames.
    #[test]
    fn counts_only_live_frames_after_the_warm_up() {
        let slot = Arc::new(Mutex::new(None));
        let mut bench = FrameBench::new(5, slot.clone());
        for _ in 0..3 {
            assert!(!bench.frame(false, None, None, [100, 100]));
        }
        let mut calls = 0;
        while !bench.frame(true, Some(0.002), Some(0.01), [100, 100]) {
            calls += 1;
            assert!(calls < 100);
        }
        assert_eq!(calls, WARM_UP_FRAMES + 5 - 1);
        let result = slot.lock().unwrap().clone().unwrap();
        assert_eq!(result.frames, 5);
        assert!((result.median_ui_cpu_ms - 2.0).abs() < 1e-9);
        assert!((result.p95_lag_ms - 10.0).abs() < 1e-9);
    }
}
