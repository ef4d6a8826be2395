//! The adaptive integrator's driver: Dormand-Prince 5(4) steps (`crate::dopri`) of the size
//! its error control picks, reported on the simulation's uniform output grid through the
//! dense output.

use crate::dopri::Dopri;

use super::equations::{Equations, State};
use super::flush_tiny;

/// The adaptive step gives up below this fraction of the output interval.
const ADAPTIVE_MIN_STEP_FRACTION: f64 = 1e-10;

/// Advances the output grid by one interval `dt`: steps ahead of the grid (`limit`, a sampled
/// controller's next sample instant, being a step boundary), then the dense output at the grid
/// point. The reason when it fails.
pub(super) fn step(
    d: &mut Dopri,
    eqs: &mut Equations,
    state: &mut State,
    dt: f64,
    limit: f64,
) -> Result<(), String> {
    let n = eqs.plant.modal.n;
    let target = state.tau + dt;
    if d.restart {
        d.restart = false;
        d.tau = state.tau;
        d.y[..n].copy_from_slice(&state.eta);
        d.y[n..].copy_from_slice(&state.vel);
        eqs.first_order_rate(&d.y, &mut d.k[0]);
        d.h_last = 0.0;
        if d.h <= 0.0 {
            d.h = dt;
        }
    }
    let min_step = ADAPTIVE_MIN_STEP_FRACTION * dt;
    loop {
        if d.tau >= target - 1e-12 * dt {
            break;
        }
        let room = limit - d.tau;
        let clamped = room > min_step && d.h >= room;
        let h = if clamped { room } else { d.h };
        for s in 2..=7 {
            d.stage_point(s, h);
            eqs.first_order_rate(&d.y_stage, &mut d.k[s - 1]);
        }
        std::mem::swap(&mut d.y_new, &mut d.y_stage);
        let err = d.error_norm(h, 2);
        if err <= 1.0 {
            let grow = d.shrink_factor(err);
            let rejected_before = d.last_rejected;
            d.last_rejected = false;
            d.accept(h, err);
            flush_tiny(&mut d.y);
            flush_tiny(&mut d.k[0]);
            let next = h / grow;
            d.h = if rejected_before { next.min(h) } else { next };
            if clamped {
                // A clamped step says nothing about the step the tolerance allows.
                d.h = d.h.max(room);
            }
        } else {
            d.stats.rejected += 1;
            d.h = h / Dopri::reject_factor(err);
            // The step after a rejection may not grow.
            d.last_rejected = true;
            if d.h < min_step {
                return Err(format!(
                    "the adaptive step fell below {min_step:.3e} tau (error norm {err:.3e}) at tau = {:.6}",
                    d.tau
                ));
            }
        }
    }
    let mut output = std::mem::take(&mut d.y_stage);
    if (d.tau - target).abs() <= 1e-12 * dt || d.h_last <= 0.0 {
        output.copy_from_slice(&d.y);
    } else {
        d.interpolate(target, &mut output);
    }
    state.eta.copy_from_slice(&output[..n]);
    state.vel.copy_from_slice(&output[n..]);
    d.y_stage = output;
    Ok(())
}
