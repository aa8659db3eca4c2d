//! The plant's real-time policy of [`PlantMachine`]: step 0 goes out and is said again every
//! 20 ms to each follower that has not answered it; once all have, the plant ticks every dt
//! (missed ticks fire back to back) and steps on the newest u_j it holds (zero-order hold).
//!
//! Layer: protocol.

use super::{Phase, PlantAction, PlantMachine, PlantReport};
use crate::protocol::{check_divergence, ProtocolError};
use mas_msgs::machine::{nanos, Nanos};
use mas_msgs::Control;
use std::time::Duration;

/// How often step 0 is said again while a follower has not answered it.
pub const AGAIN: Nanos = 20_000_000;

/// What the real-time plant measured, for its stats.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RealtimeReport {
    /// When the ticking began (every follower had answered step 0).
    pub started: Nanos,
    /// Per accepted control: its arrival minus the publication of the step it answers.
    pub meas_to_control: Vec<Nanos>,
    /// Per tick: when it ran minus when it was due.
    pub tick_lateness: Vec<Nanos>,
}

/// Real-time-only state.
#[derive(Debug)]
pub(super) struct Realtime {
    /// The newest step each follower's held u_j was computed for.
    newest: Vec<Option<u64>>,
    /// When each step's measurements went out.
    published: Vec<Option<Nanos>>,
    /// The tick period, dt.
    period: Nanos,
    report: RealtimeReport,
}

impl Realtime {
    pub(super) fn new(followers: usize, last: u64, dt: f64) -> Self {
        let steps = usize::try_from(last).unwrap_or(usize::MAX).saturating_add(1);
        let period = Duration::try_from_secs_f64(dt).map_or(Nanos::MAX, nanos).max(1);
        Realtime {
            newest: vec![None; followers],
            published: vec![None; steps.min(1 << 24)],
            period,
            report: RealtimeReport::default(),
        }
    }
}

impl PlantMachine {
    /// Real time: step 0 out (measurements and /clock), then wait for every follower's answer.
    pub(super) fn rt_first(&mut self, now: Nanos) {
        self.apply_disturbance();
        if let Err(e) = check_divergence(&self.sc, 0, &self.x) {
            return self.fail(e);
        }
        self.publish(0, true);
        self.rt_published(0, now);
        self.phase = Phase::Answers {
            began: now,
            again: now.saturating_add(AGAIN),
        };
    }

    fn rt_published(&mut self, k: u64, now: Nanos) {
        if let Some(p) = self.rt.as_mut().and_then(|r| r.published.get_mut(k as usize)) {
            *p = Some(now);
        }
    }

    /// Whether every follower has answered step 0.
    pub(super) fn rt_all_answered(&self) -> bool {
        self.rt.as_ref().is_some_and(|r| r.newest.iter().all(Option::is_some))
    }

    /// Every follower answered step 0: the clock starts now.
    pub(super) fn rt_start_ticking(&mut self, now: Nanos) {
        if let Some(r) = self.rt.as_mut() {
            r.report.started = now;
        }
        self.phase = Phase::Ticking { k: 0 };
        if self.sc.timing.steps() == 0 {
            self.rt_finish(now);
        }
    }

    /// Follower j's control: the newest step wins; its latency if its step was published.
    pub(super) fn rt_control(&mut self, now: Nanos, j: usize, msg: Control) {
        let Some(rt) = self.rt.as_mut() else {
            return;
        };
        if let Some(s) = self.controls.offer_latest(j, msg, &mut rt.newest) {
            if let Some(Some(p)) = rt.published.get(s as usize) {
                rt.report.meas_to_control.push(now.saturating_sub(*p));
            }
        }
    }

    /// When the next tick is due.
    pub(super) fn rt_due(&self, k: u64) -> Option<Nanos> {
        let rt = self.rt.as_ref()?;
        Some(rt.report.started.saturating_add(rt.period.saturating_mul(k + 1)))
    }

    /// A real-time timer: step 0 said again, the absent time-out, or one tick.
    pub(super) fn rt_timeout(&mut self, now: Nanos) {
        match self.phase {
            Phase::Answers { began, again } if now >= again => self.rt_again(now, began, again),
            Phase::Ticking { k } if self.rt_due(k).is_some_and(|due| now >= due) => self.rt_tick(now, k),
            _ => {}
        }
    }

    /// Step 0 again to each follower that has not answered it, or the absent time-out.
    fn rt_again(&mut self, now: Nanos, began: Nanos, again: Nanos) {
        let timeout = self.sc.timing.absent_timeout();
        let silent: Vec<usize> = match &self.rt {
            Some(rt) => (0..rt.newest.len()).filter(|&j| rt.newest[j].is_none()).collect(),
            None => return,
        };
        if now.saturating_sub(began) > nanos(timeout) {
            return self.fail(ProtocolError::Unanswered {
                followers: silent.iter().map(|j| j + 1).collect(),
                timeout_s: timeout.as_secs_f64(),
            });
        }
        for j in silent {
            self.measure(j, 0);
        }
        self.phase = Phase::Answers {
            began,
            again: again.saturating_add(AGAIN),
        };
    }

    /// Tick k+1: x(t_k) -> x(t_{k+1}) with the newest u_j held over the interval, then its
    /// measurements and /clock; the last one ends the run.
    fn rt_tick(&mut self, now: Nanos, k: u64) {
        let due = self.rt_due(k).unwrap_or(now);
        if let Some(r) = self.rt.as_mut() {
            r.report.tick_lateness.push(now.saturating_sub(due));
        }
        self.apply_disturbance();
        let timing = &self.sc.timing;
        self.model
            .rk4_step_all(timing.t(k), timing.dt, &mut self.x, &self.controls.held);
        let k = k + 1;
        if let Err(e) = check_divergence(&self.sc, k, &self.x) {
            return self.fail(e);
        }
        self.publish(k, true);
        self.rt_published(k, now);
        let (every, last) = (self.sc.timing.clock_every(), self.sc.timing.steps());
        if k.is_multiple_of(every) || k == last {
            self.out.push_back(PlantAction::Progress(k));
        }
        self.phase = Phase::Ticking { k };
        if k >= last {
            self.rt_finish(now);
        }
    }

    fn rt_finish(&mut self, now: Nanos) {
        let realtime = self.rt.as_mut().map(|r| std::mem::take(&mut r.report));
        let report = PlantReport {
            realtime,
            ..self.report(now)
        };
        self.out.push_back(PlantAction::Finished(Box::new(report)));
        self.phase = Phase::Over;
    }
}
