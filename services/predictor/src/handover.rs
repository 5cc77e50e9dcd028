//! The predictor's side of a hot-swap: which answers to publish around a `SwapOrder`.
//!
//! A standby predictor computes every answer (its state follows the running one's) but holds
//! them; on the order naming it the new generation, it publishes the held answers from the
//! hand-over sequence H on, and everything after. The running predictor, on the order naming
//! it the old generation, publishes the answers before H and then is done (it exits).

use ipc_schema::{Prediction, SwapOrder};
use std::collections::VecDeque;

/// Answers a standby keeps while waiting for its order (a throw at 1 kHz fits).
const HELD: usize = 4096;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Publishing answers to samples from this sequence on (0: everything).
    Serving(u64),
    Standby,
    Retiring(u64),
}

/// Decides, answer by answer, what this predictor publishes.
#[derive(Debug)]
pub struct Handover {
    generation: u32,
    role: Role,
    held: VecDeque<Prediction>,
    released: Vec<Prediction>,
    last_answered: Option<u64>,
    done: bool,
}

impl Handover {
    /// The policy of the predictor of `generation`, started in standby or not.
    pub fn new(generation: u32, standby: bool) -> Self {
        Handover {
            generation,
            role: if standby { Role::Standby } else { Role::Serving(0) },
            held: VecDeque::new(),
            released: vec![],
            last_answered: None,
            done: false,
        }
    }

    /// Takes a swap order (orders for other generations are ignored).
    pub fn order(&mut self, o: &SwapOrder) {
        let h = o.handover_sequence;
        match self.role {
            Role::Standby if o.new_generation == self.generation => {
                self.released.extend(self.held.drain(..).filter(|p| p.track_sequence >= h));
                self.role = Role::Serving(h);
            }
            Role::Serving(_) if o.old_generation == self.generation && o.new_generation > self.generation => {
                self.role = Role::Retiring(h);
                // Everything before H already answered (or nothing was ever seen): done now.
                if self.last_answered.is_none_or(|l| l + 1 >= h) {
                    self.done = true;
                }
            }
            _ => {}
        }
    }

    /// Takes one computed answer; returns what to publish now.
    pub fn answer(&mut self, p: Prediction) -> Option<Prediction> {
        self.last_answered = Some(p.track_sequence);
        match self.role {
            Role::Serving(from) => (p.track_sequence >= from).then_some(p),
            Role::Standby => {
                if self.held.len() == HELD {
                    self.held.pop_front();
                }
                self.held.push_back(p);
                None
            }
            Role::Retiring(h) if p.track_sequence < h => {
                if p.track_sequence + 1 >= h {
                    self.done = true;
                }
                Some(p)
            }
            Role::Retiring(_) => {
                self.done = true;
                None
            }
        }
    }

    /// Held answers released by the order, to publish now.
    pub fn release(&mut self) -> Vec<Prediction> {
        std::mem::take(&mut self.released)
    }

    /// The retiring predictor has answered everything before the hand-over.
    pub fn done(&self) -> bool {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(seq: u64) -> Prediction {
        Prediction { track_sequence: seq, ..Prediction::default() }
    }

    fn order(old: u32, new: u32, h: u64) -> SwapOrder {
        SwapOrder { old_generation: old, new_generation: new, handover_sequence: h, ..SwapOrder::default() }
    }

    #[test]
    fn old_and_new_together_answer_every_sample_exactly_once() {
        let (mut old, mut new) = (Handover::new(0, false), Handover::new(1, true));
        let mut published = vec![];
        for seq in 0..10 {
            published.extend(old.answer(p(seq)).map(|x| x.track_sequence));
            assert!(new.answer(p(seq)).is_none(), "standby holds");
        }
        // Order: hand over at 14. The new one already computed 0..10, publishes nothing yet.
        old.order(&order(0, 1, 14));
        new.order(&order(0, 1, 14));
        assert!(new.release().is_empty(), "nothing held at or after 14 yet");
        for seq in 10..20 {
            published.extend(old.answer(p(seq)).map(|x| x.track_sequence));
            published.extend(new.answer(p(seq)).map(|x| x.track_sequence));
        }
        published.sort();
        assert_eq!(published, (0..20).collect::<Vec<_>>());
        assert!(old.done());
    }

    #[test]
    fn a_late_order_releases_the_held_answers_from_the_handover_on() {
        let mut new = Handover::new(3, true);
        for seq in 100..110 {
            assert!(new.answer(p(seq)).is_none());
        }
        new.order(&order(2, 3, 105));
        let r: Vec<u64> = new.release().iter().map(|x| x.track_sequence).collect();
        assert_eq!(r, (105..110).collect::<Vec<_>>());
        assert!(new.answer(p(110)).is_some());
    }

    #[test]
    fn orders_for_other_generations_are_ignored_and_an_idle_retiree_is_done_at_once() {
        let mut h = Handover::new(5, false);
        h.order(&order(4, 5, 0)); // stale: names 5 as the new one, but 5 is serving
        h.order(&order(3, 4, 0)); // older swap
        assert!(!h.done());
        assert!(h.answer(p(7)).is_some());
        h.order(&order(5, 6, 8));
        assert!(h.done(), "sample 7 answered, hand-over at 8");
    }
}
