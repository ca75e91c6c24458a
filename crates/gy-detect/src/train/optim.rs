//! yolov5 v7.0's optimiser and schedule: SGD with Nesterov momentum 0.937 over three groups
//! (weights with decay, BatchNorm weights and biases without), linear lr from lr0 0.01 to
//! lr0 x lrf (0.01), a warm-up over max(3 epochs, 100 iterations) in which the bias lr falls
//! from 0.1 and the momentum rises from 0.8 while the others rise from 0, gradient
//! accumulation to a nominal batch of 64, and the weights' exponential moving average.

use super::params::{Group, ParamStore};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimHyp {
    pub lr0: f64,
    pub lrf: f64,
    pub momentum: f64,
    pub weight_decay: f64,
    pub warmup_epochs: f64,
    pub warmup_momentum: f64,
    pub warmup_bias_lr: f64,
}

impl OptimHyp {
    pub fn scratch_low() -> OptimHyp {
        OptimHyp {
            lr0: 0.01,
            lrf: 0.01,
            momentum: 0.937,
            weight_decay: 5e-4,
            warmup_epochs: 3.0,
            warmup_momentum: 0.8,
            warmup_bias_lr: 0.1,
        }
    }
}

/// train.py's nominal batch size.
pub const NBS: usize = 64;

/// np.interp for an increasing two-point x.
fn interp(x: f64, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> f64 {
    if x <= x0 {
        y0
    } else if x >= x1 {
        y1
    } else {
        y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    }
}

/// The schedule of one run: how many batches to accumulate and each group's lr and momentum
/// at an iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    pub hyp: OptimHyp,
    pub epochs: usize,
    pub batch: usize,
    pub batches_per_epoch: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub accumulate: usize,
    /// lr of the weight, BatchNorm-weight and bias groups.
    pub lr: [f64; 3],
    pub momentum: f64,
}

impl Schedule {
    pub fn warmup_iterations(&self) -> usize {
        ((self.hyp.warmup_epochs * self.batches_per_epoch as f64).round() as usize).max(100)
    }

    /// `lf(epoch)`, the linear schedule.
    fn lf(&self, epoch: usize) -> f64 {
        (1.0 - epoch as f64 / self.epochs as f64) * (1.0 - self.hyp.lrf) + self.hyp.lrf
    }

    /// The weight decay after train.py's scaling by the effective batch.
    pub fn weight_decay(&self) -> f64 {
        let accumulate = (NBS as f64 / self.batch as f64).round().max(1.0);
        self.hyp.weight_decay * self.batch as f64 * accumulate / NBS as f64
    }

    /// At iteration `ni` (batches since the start) of `epoch`.
    pub fn at(&self, ni: usize, epoch: usize) -> Step {
        let base = self.hyp.lr0 * self.lf(epoch);
        let nw = self.warmup_iterations();
        let mut accumulate = (NBS as f64 / self.batch as f64).round().max(1.0) as usize;
        let mut lr = [base; 3];
        let mut momentum = self.hyp.momentum;
        if ni <= nw {
            let xi = (0.0, nw as f64);
            accumulate = interp(ni as f64, xi, (1.0, NBS as f64 / self.batch as f64))
                .round()
                .max(1.0) as usize;
            lr = [
                interp(ni as f64, xi, (0.0, base)),
                interp(ni as f64, xi, (0.0, base)),
                interp(ni as f64, xi, (self.hyp.warmup_bias_lr, base)),
            ];
            momentum = interp(ni as f64, xi, (self.hyp.warmup_momentum, self.hyp.momentum));
        }
        Step {
            accumulate,
            lr,
            momentum,
        }
    }
}

/// torch.optim.SGD(nesterov=True, dampening 0) state.
#[derive(Debug, Clone)]
pub struct Sgd {
    pub momentum_buffers: Vec<Vec<f32>>,
    pub weight_decay: f64,
}

impl Sgd {
    pub fn new(params: &ParamStore, weight_decay: f64) -> Sgd {
        Sgd {
            momentum_buffers: params.params.iter().map(|p| vec![0.0; p.value.len()]).collect(),
            weight_decay,
        }
    }

    /// One step with the gradients in `params` (not cleared here).
    pub fn step(&mut self, params: &mut ParamStore, step: &Step) {
        for (p, buf) in params.params.iter_mut().zip(&mut self.momentum_buffers) {
            let (lr, decay) = match p.group {
                Group::Weight => (step.lr[0], self.weight_decay),
                Group::BnWeight => (step.lr[1], 0.0),
                Group::Bias => (step.lr[2], 0.0),
            };
            let (lr, decay, mom) = (lr as f32, decay as f32, step.momentum as f32);
            for ((v, &g), b) in p.value.iter_mut().zip(&p.grad).zip(buf.iter_mut()) {
                let g = g + decay * *v;
                *b = mom * *b + g;
                *v -= lr * (g + mom * *b);
            }
        }
    }
}

/// The EMA's schedule: after `updates` optimizer steps its decay is
/// `decay * (1 - exp(-updates / tau))`.
///
/// yolov5 fixes decay 0.9999 and tau 2000 steps ([`EmaHyp::YOLOV5`], the default), made for
/// runs of 10^5 steps and more. A short run never gets near that decay: with accumulation to
/// a nominal batch of 64, an epoch of 3600 images at batch 16 is 56 steps, and after a
/// 10-epoch fine-tune (563 steps) the decay is 0.24, so the "EMA" is in effect the raw weights
/// of the last step or two. A short run takes a smaller `tau` and `decay` (0.99 averages over
/// about the last 100 steps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmaHyp {
    pub decay: f64,
    pub tau: f64,
}

impl EmaHyp {
    pub const YOLOV5: EmaHyp = EmaHyp {
        decay: 0.9999,
        tau: 2000.0,
    };

    /// The decay after `updates` steps.
    pub fn at(&self, updates: u64) -> f64 {
        self.decay * (1.0 - (-(updates as f64) / self.tau).exp())
    }
}

impl Default for EmaHyp {
    fn default() -> EmaHyp {
        EmaHyp::YOLOV5
    }
}

/// yolov5's ModelEMA over parameters and buffers, with the schedule of [`EmaHyp`].
#[derive(Debug, Clone)]
pub struct Ema {
    pub model: ParamStore,
    pub updates: u64,
    pub hyp: EmaHyp,
}

impl Ema {
    pub fn new(model: &ParamStore, hyp: EmaHyp) -> Ema {
        Ema {
            model: model.clone(),
            updates: 0,
            hyp,
        }
    }

    pub fn update(&mut self, model: &ParamStore) {
        self.updates += 1;
        let d = self.hyp.at(self.updates) as f32;
        for (e, m) in self.model.values_mut().zip(model.values()) {
            e.iter_mut().zip(m).for_each(|(a, &b)| *a = d * *a + (1.0 - d) * b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_follows_train_py() {
        let s = Schedule {
            hyp: OptimHyp::scratch_low(),
            epochs: 300,
            batch: 16,
            batches_per_epoch: 100,
        };
        assert_eq!(s.warmup_iterations(), 300);
        let first = s.at(0, 0);
        assert_eq!(first.accumulate, 1);
        assert_eq!(first.lr, [0.0, 0.0, 0.1]);
        assert!((first.momentum - 0.8).abs() < 1e-12);
        let after = s.at(400, 4);
        assert_eq!(after.accumulate, 4);
        let lr = 0.01 * ((1.0 - 4.0 / 300.0) * 0.99 + 0.01);
        assert!(after.lr.iter().all(|v| (v - lr).abs() < 1e-15));
        assert!((s.weight_decay() - 5e-4).abs() < 1e-15);
    }

    #[test]
    fn nesterov_sgd_matches_torch() {
        // torch: p=1.0, g=0.5, lr 0.1, momentum 0.9, wd 0.1, nesterov: two steps.
        let mut store = ParamStore::default();
        store.add_param("w".into(), vec![1], vec![1.0], Group::Weight);
        store.params[0].grad = vec![0.5];
        let mut sgd = Sgd::new(&store, 0.1);
        let step = Step {
            accumulate: 1,
            lr: [0.1; 3],
            momentum: 0.9,
        };
        sgd.step(&mut store, &step);
        // g' = 0.6, buf = 0.6, p = 1 - 0.1 * (0.6 + 0.54) = 0.886
        assert!((store.params[0].value[0] - 0.886).abs() < 1e-6);
        sgd.step(&mut store, &step);
        // g' = 0.5 + 0.0886 = 0.5886, buf = 0.54 + 0.5886 = 1.1286, p = 0.886 - 0.1 * (0.5886 + 1.01574)
        assert!((store.params[0].value[0] - (0.886 - 0.1 * (0.5886 + 0.9 * 1.1286))).abs() < 1e-6);
    }

    #[test]
    fn ema_follows_its_schedule() {
        assert!((EmaHyp::YOLOV5.at(563) - 0.9999 * (1.0 - (-563.0f64 / 2000.0).exp())).abs() < 1e-15);
        let short = EmaHyp { decay: 0.99, tau: 50.0 };
        let mut store = ParamStore::default();
        store.add_param("w".into(), vec![1], vec![0.0], Group::Weight);
        let mut ema = Ema::new(&store, short);
        let mut expect = 0.0f64;
        for step in 1..=2000u64 {
            store.params[0].value[0] = step as f32;
            ema.update(&store);
            let d = short.at(step);
            expect = d * expect + (1.0 - d) * step as f64;
        }
        assert_eq!(ema.updates, 2000);
        assert!((ema.model.params[0].value[0] as f64 - expect).abs() < 1e-3 * expect);
        // Once warm, the average of a steady ramp lags it by decay / (1 - decay) = 99 steps.
        let lag = 2000.0 - ema.model.params[0].value[0];
        assert!((lag - 99.0).abs() < 1.0, "lag {lag}");
    }
}
