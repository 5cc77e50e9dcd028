//! The training loop: length-bucketed masked batches, the batch split over both cores, Adam
//! with exponential learning-rate decay, global gradient clipping, validation every epoch and
//! best-model keeping.

use crate::encoder::Encoder;
use crate::labelled::Labelled;
use crate::lstm::LstmWeights;
use crate::lstm::train::{
    Adam, Batch, Cache, Loss, Sequence, State, backward, clip_grad_norm, forward,
};
use crate::model::ModelMeta;
use rand::SeedableRng;
use rand::seq::SliceRandom;

/// Training hyper-parameters (the seed's: Adam, lr 0.01 with decay, MSE on every step).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TrainConfig {
    /// Hidden units.
    pub hidden: usize,
    /// Passes over the training set.
    pub epochs: usize,
    /// Sequences per batch.
    pub batch: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// Learning rate multiplied by this after every epoch.
    pub lr_decay: f64,
    /// Global gradient-norm limit.
    pub clip: f64,
    /// Seed of the initial weights and the batch order.
    pub seed: u64,
    /// Threads per batch (the batch is split between them).
    pub threads: usize,
    /// How errors are scored (training and validation alike).
    pub loss: Loss,
    /// Truncated BPTT: longer batches are trained in windows of this many steps, one update
    /// each, the state carried from window to window (0: whole sequences).
    pub tbptt: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            hidden: 350,
            epochs: 20,
            batch: 32,
            lr: 0.01,
            lr_decay: 0.85,
            clip: 1.0,
            seed: 1,
            threads: 2,
            loss: Loss::Mse,
            tbptt: 0,
        }
    }
}

/// The loss a model of this kind trains with: the seed's MSE for a plain model; for a
/// physics-informed one a Huber loss a tenth of a correction unit wide (about 1 px and 2 ms
/// early on), nearly an absolute error: its targets are heavy-tailed (the physics before its
/// first fit, a bounce nobody could see coming), and the end-point errors are judged by
/// their medians.
pub fn loss_for(meta: &ModelMeta) -> Loss {
    if meta.prior.is_some() {
        Loss::Huber(0.1)
    } else {
        Loss::Mse
    }
}

/// What one epoch did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EpochReport {
    /// Epoch number from 1.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Validation loss.
    pub val_loss: f64,
    /// Learning rate used.
    pub lr: f64,
    /// Wall time of the epoch, s.
    pub seconds: f64,
}

/// Turns labelled trajectories into the model's sequences (inputs and targets at every step),
/// through the same `Encoder` the run-time predictor uses. The trajectories are encoded in
/// order by one encoder, as a live predictor meets them.
pub fn sequences(items: &[Labelled], meta: &ModelMeta) -> Vec<Sequence> {
    let mut enc = Encoder::new(meta);
    let n_in = enc.inputs();
    items
        .iter()
        .map(|l| {
            enc.reset();
            let mut s = Sequence {
                inputs: Vec::with_capacity(n_in * l.samples.len()),
                targets: Vec::with_capacity(2 * l.samples.len()),
            };
            for (k, p) in l.samples.iter().enumerate() {
                let mut p = *p;
                if k == 0 {
                    p.dt_us = 0;
                }
                s.inputs.extend_from_slice(&enc.encode(&p)[..n_in]);
                s.targets
                    .extend_from_slice(&enc.target(&p, l.y_f_px, l.t_f_us));
            }
            s
        })
        .collect()
}

/// Fresh weights for a model of `meta`'s inputs. A physics-informed model starts with a zero
/// head: its first answer is the physics baseline's, and training moves it only where the
/// validation loss says the correction pays.
pub fn fresh_weights(meta: &ModelMeta, hidden: usize, seed: u64) -> LstmWeights {
    let inputs = Encoder::new(meta).inputs();
    let mut w = LstmWeights::init(inputs, hidden, 2, seed);
    if meta.prior.is_some() {
        w.head_weight.iter_mut().for_each(|v| *v = 0.0);
        w.head_bias.iter_mut().for_each(|v| *v = 0.0);
    }
    w
}

/// Batches of similar length (sorted by length, cut every `size`): little padding.
fn buckets(seqs: &[Sequence], size: usize) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..seqs.len()).collect();
    idx.sort_by_key(|&i| seqs[i].len(3));
    idx.chunks(size.max(1)).map(|c| c.to_vec()).collect()
}

/// The sequences of one batch split into a part per thread.
fn parts(seqs: &[&Sequence], threads: usize, w: &LstmWeights, loss: Loss) -> Vec<Batch> {
    seqs.chunks(seqs.len().div_ceil(threads.max(1)).max(1))
        .map(|part| Batch::new(part, w.input, w.output).with_loss(loss))
        .collect()
}

/// What one update's batch gave: its mean loss, the valid steps, and each part's state after
/// its last step (where a next window starts); the gradient of the mean is in the
/// workspace's `sum`.
struct Step {
    loss: f64,
    valid: usize,
    finals: Vec<State>,
}

/// Buffers of the training loop, made once: a forward cache and a gradient per thread and the
/// batch's summed gradient. Reused rather than allocated per update, since a fresh 2 MB
/// gradient is fresh pages to fault in (on 2 cores half the time went to the kernel with
/// truncated BPTT's four updates a batch).
struct Workspace {
    caches: Vec<Cache>,
    grads: Vec<LstmWeights>,
    sum: LstmWeights,
}

impl Workspace {
    fn new(w: &LstmWeights, threads: usize) -> Self {
        let zero = || LstmWeights::zeros(w.input, w.hidden, w.output);
        Workspace {
            caches: (0..threads.max(1)).map(|_| Cache::default()).collect(),
            grads: (0..threads.max(1)).map(|_| zero()).collect(),
            sum: zero(),
        }
    }
}

fn zero_fill(g: &mut LstmWeights) {
    for p in g.params_mut() {
        p.fill(0.0);
    }
}

/// Loss and gradient (into `ws.sum`) of a batch given as parts, one thread each.
fn parts_grad(w: &LstmWeights, parts: &[Batch], ws: &mut Workspace) -> Step {
    let results: Vec<(f64, usize, State)> = std::thread::scope(|s| {
        let handles: Vec<_> = parts
            .iter()
            .zip(ws.caches.iter_mut().zip(ws.grads.iter_mut()))
            .map(|(b, (cache, g))| {
                s.spawn(move || {
                    let loss = forward(w, b, cache);
                    zero_fill(g);
                    backward(w, b, cache, g);
                    (loss, b.valid, cache.final_state(b.steps, b.size, w.hidden))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or((f64::NAN, 0, (vec![], vec![]))))
            .collect()
    });
    // Each part's gradient is of its own mean; weight them back into the mean of the batch.
    let total: usize = results.iter().map(|r| r.1).sum();
    zero_fill(&mut ws.sum);
    let mut loss = 0.0;
    let mut finals = vec![];
    for ((l, n, last), gp) in results.into_iter().zip(&ws.grads) {
        let f = n as f32 / total.max(1) as f32;
        if n > 0 {
            loss += l * n as f64 / total as f64;
        }
        for (a, b) in ws.sum.params_mut().into_iter().zip(gp.params()) {
            a.iter_mut().zip(b.iter()).for_each(|(x, y)| *x += f * y);
        }
        finals.push(last);
    }
    Step {
        loss,
        valid: total,
        finals,
    }
}

/// Loss and gradient of one batch, the batch split across `threads` threads.
#[cfg(test)]
fn batch_grad(
    w: &LstmWeights,
    seqs: &[&Sequence],
    threads: usize,
    loss: Loss,
    ws: &mut Workspace,
) -> (f64, LstmWeights, usize) {
    let step = parts_grad(w, &parts(seqs, threads, w, loss), ws);
    (step.loss, ws.sum.clone(), step.valid)
}

/// Mean loss over `seqs` (validation).
pub fn evaluate(w: &LstmWeights, seqs: &[Sequence], batch: usize, loss: Loss) -> f64 {
    let mut cache = Cache::default();
    let (mut sum, mut n) = (0.0, 0usize);
    for b in buckets(seqs, batch) {
        let refs: Vec<&Sequence> = b.iter().map(|&i| &seqs[i]).collect();
        let bt = Batch::new(&refs, w.input, w.output).with_loss(loss);
        sum += forward(w, &bt, &mut cache) * bt.valid as f64;
        n += bt.valid;
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// What [`train`] returns.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The weights of the best validation epoch (the start counts as epoch 0).
    pub weights: LstmWeights,
    /// Every epoch's report.
    pub reports: Vec<EpochReport>,
    /// The starting weights' validation loss.
    pub start_val_loss: f64,
    /// The epoch `weights` are from (0: no epoch beat the start).
    pub best_epoch: usize,
}

/// Trains from `init` (a base model, or `fresh_weights`), keeping the best validation epoch.
/// `progress` is called after each epoch.
pub fn train(
    train: &[Sequence],
    val: &[Sequence],
    cfg: &TrainConfig,
    init: LstmWeights,
    mut progress: impl FnMut(&EpochReport),
) -> Trained {
    let mut w = init;
    let mut adam = Adam::new(&w, cfg.lr);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(cfg.seed);
    let mut order = buckets(train, cfg.batch);
    let mut ws = Workspace::new(&w, cfg.threads);
    let start_val_loss = evaluate(&w, val, cfg.batch, cfg.loss);
    let mut best = (start_val_loss, w.clone(), 0);
    let mut reports = vec![];
    for epoch in 1..=cfg.epochs {
        let start = std::time::Instant::now();
        order.shuffle(&mut rng);
        let (mut sum, mut n) = (0.0, 0usize);
        for b in &order {
            let refs: Vec<&Sequence> = b.iter().map(|&i| &train[i]).collect();
            let whole = parts(&refs, cfg.threads, &w, cfg.loss);
            let steps = whole.iter().map(|p| p.steps).max().unwrap_or(0);
            let window = if cfg.tbptt == 0 { steps } else { cfg.tbptt };
            let mut states = vec![(vec![], vec![]); whole.len()];
            for from in (0..steps.max(1)).step_by(window.max(1)) {
                let step = if window >= steps {
                    parts_grad(&w, &whole, &mut ws)
                } else {
                    let windows: Vec<Batch> = whole
                        .iter()
                        .zip(&states)
                        .map(|(p, st)| p.window(from, from + window, st.clone()))
                        .collect();
                    parts_grad(&w, &windows, &mut ws)
                };
                states = step.finals;
                if step.valid == 0 || !step.loss.is_finite() {
                    continue;
                }
                clip_grad_norm(&mut ws.sum, cfg.clip);
                adam.step(&mut w, &ws.sum);
                sum += step.loss * step.valid as f64;
                n += step.valid;
            }
        }
        let val_loss = evaluate(&w, val, cfg.batch, cfg.loss);
        let r = EpochReport {
            epoch,
            train_loss: sum / n.max(1) as f64,
            val_loss,
            lr: adam.lr,
            seconds: start.elapsed().as_secs_f64(),
        };
        if val_loss < best.0 {
            best = (val_loss, w.clone(), epoch);
        }
        progress(&r);
        reports.push(r);
        adam.lr *= cfg.lr_decay;
    }
    Trained {
        weights: best.1,
        reports,
        start_val_loss,
        best_epoch: best.2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoint::TrackInput;

    /// Straight-line "throws": y_F is the row where the line reaches x = 290, a function the
    /// LSTM can learn from a handful of samples.
    fn lines(n: usize, seed: u64) -> Vec<Labelled> {
        let mut s = seed;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|k| {
                let (y0, slope, v) = (60.0 + 120.0 * r(), -0.3 + 0.6 * r(), 400.0 + 300.0 * r());
                let samples: Vec<TrackInput> = (0..20)
                    .map(|j| {
                        let x = 10.0 + 12.0 * j as f64;
                        TrackInput {
                            trajectory: k as u32,
                            t_us: (x / v * 1e6) as i64,
                            dt_us: if j == 0 { 0 } else { (12.0 / v * 1e6) as i64 },
                            x_px: x,
                            y_px: y0 + slope * x,
                            sampling: ipc_schema::Sampling::Events,
                        }
                    })
                    .collect();
                Labelled {
                    trajectory: k as u32,
                    samples,
                    y_f_px: y0 + slope * 290.0,
                    t_f_us: (290.0 / v * 1e6) as i64,
                }
            })
            .collect()
    }

    fn plain() -> ModelMeta {
        ModelMeta {
            sampling: "events".into(),
            geometry: Default::default(),
            normalisation: Default::default(),
            prior: None,
            manifest: serde_json::Value::Null,
        }
    }

    /// Training and validation sequences of a plain model: straight lines drawn from `seed`
    /// and `seed + 1`.
    fn line_sets(train: usize, val: usize, seed: u64) -> (Vec<Sequence>, Vec<Sequence>) {
        let meta = plain();
        (
            sequences(&lines(train, seed), &meta),
            sequences(&lines(val, seed + 1), &meta),
        )
    }

    #[test]
    fn training_learns_a_simple_end_point_and_keeps_the_best_epoch() {
        let meta = plain();
        let (tr, va) = line_sets(96, 32, 1);
        let cfg = TrainConfig {
            hidden: 16,
            epochs: 15,
            batch: 16,
            lr: 0.01,
            lr_decay: 0.9,
            clip: 1.0,
            seed: 3,
            threads: 2,
            loss: Loss::Mse,
            tbptt: 0,
        };
        let before = evaluate(&LstmWeights::init(3, 16, 2, 3), &va, 16, Loss::Mse);
        let t = train(&tr, &va, &cfg, fresh_weights(&meta, 16, 3), |_| {});
        let (w, reports) = (&t.weights, &t.reports);
        let after = evaluate(w, &va, 16, Loss::Mse);
        assert_eq!(reports.len(), 15);
        assert!((t.start_val_loss - before).abs() < 1e-12);
        assert!(t.best_epoch > 0);
        assert!(after < before * 0.2, "validation loss {before} → {after}");
        let best = reports
            .iter()
            .map(|r| r.val_loss)
            .fold(f64::INFINITY, f64::min);
        assert!(
            (after - best).abs() < 1e-9,
            "the best epoch's weights are returned"
        );

        // From those weights, steps far too large only make it worse: no epoch beats the
        // start, and the start is what comes back.
        let wild = TrainConfig {
            epochs: 2,
            lr: 1.0,
            ..cfg
        };
        let again = train(&tr, &va, &wild, w.clone(), |_| {});
        assert!(
            again
                .reports
                .iter()
                .all(|r| r.val_loss > again.start_val_loss)
        );
        assert_eq!(again.best_epoch, 0);
        assert_eq!(again.weights.params(), w.params());
    }

    #[test]
    fn truncated_bptt_trains_in_windows_and_a_window_as_long_as_the_batch_is_plain_bptt() {
        let meta = plain();
        let (tr, va) = line_sets(64, 16, 5);
        let cfg = TrainConfig {
            hidden: 12,
            epochs: 4,
            batch: 16,
            lr_decay: 0.9,
            seed: 2,
            ..TrainConfig::default()
        };
        let start = fresh_weights(&meta, 12, 2);
        let plain_run = train(&tr, &va, &cfg, start.clone(), |_| {});
        // The sequences have 20 steps: a window of 20 (or more) is one window a batch.
        let long = train(
            &tr,
            &va,
            &TrainConfig { tbptt: 20, ..cfg },
            start.clone(),
            |_| {},
        );
        assert_eq!(long.weights.params(), plain_run.weights.params());
        // Windows of 5 steps: four updates a batch, a different path, and it learns.
        let short = train(
            &tr,
            &va,
            &TrainConfig { tbptt: 5, ..cfg },
            start.clone(),
            |_| {},
        );
        assert_ne!(short.weights.params(), plain_run.weights.params());
        let last = short.reports.last().expect("epochs").val_loss;
        assert!(
            last < 0.5 * short.start_val_loss,
            "{} → {last}",
            short.start_val_loss
        );
    }

    #[test]
    fn a_split_batch_has_the_gradient_of_the_whole_batch() {
        let seqs = sequences(&lines(6, 4), &plain());
        let refs: Vec<&Sequence> = seqs.iter().collect();
        let w = LstmWeights::init(3, 8, 2, 1);
        let mut ws = Workspace::new(&w, 2);
        let (l1, g1, _) = batch_grad(&w, &refs, 1, Loss::Mse, &mut ws);
        let (l2, g2, _) = batch_grad(&w, &refs, 2, Loss::Mse, &mut ws);
        assert!((l1 - l2).abs() < 1e-6);
        for (a, b) in g1.params().iter().zip(g2.params()) {
            for (x, y) in a.iter().zip(b.iter()) {
                assert!((x - y).abs() < 1e-5 + 1e-4 * x.abs());
            }
        }
    }
}
