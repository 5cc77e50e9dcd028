//! The predictor's side of a hot-swap: which answers to publish around the two `SwapOrder`s.
//!
//! A standby predictor computes every answer (its state follows the running one's) but holds
//! them, and watches the prediction channel for the answers of older generations. On the
//! hand-over order (H), the running predictor publishes the answers before H and then is done
//! (it exits); the new one keeps holding, because an order that reaches the old one late lets
//! it answer a few samples past H. On the second order (the old one has exited, so every
//! answer it published is already in the new one's queue), the new one publishes the held
//! answers from max(H, the old one's last + 1) on, and everything after: each track sample is
//! answered exactly once.

use ipc_schema::{Prediction, SWAP_PHASE_HAND_OVER, SWAP_PHASE_RETIRED, SwapOrder};
use std::collections::VecDeque;

/// Answers a standby keeps while waiting for its order (a throw at 1 kHz fits).
const HELD: usize = 4096;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Publishing answers to samples from this sequence on (0: everything).
    Serving(u64),
    Standby,
    /// Ordered to take over at H; holding until the old one has exited.
    TakingOver(u64),
    /// Answering [from, H): it never answers below where it took over, even for history
    /// samples it is still catching up on when the next swap begins.
    Retiring(u64, u64),
}

/// Decides, answer by answer, what this predictor publishes.
#[derive(Debug)]
pub struct Handover {
    generation: u32,
    role: Role,
    held: VecDeque<Prediction>,
    released: Vec<Prediction>,
    last_answered: Option<u64>,
    /// Highest track sample an older generation was seen answering while this one waited.
    old_last: Option<u64>,
    /// One past the newest sample published before this predictor subscribed (the running
    /// predictor answered those, before this one could watch it).
    history_end: u64,
    done: bool,
}

impl Handover {
    /// The policy of the predictor of `generation`, started in standby or not.
    pub fn new(generation: u32, standby: bool) -> Self {
        Handover {
            generation,
            role: if standby {
                Role::Standby
            } else {
                Role::Serving(0)
            },
            held: VecDeque::new(),
            released: vec![],
            last_answered: None,
            old_last: None,
            history_end: 0,
            done: false,
        }
    }

    /// Whether this predictor still waits to take over (and must watch the prediction channel).
    pub fn waiting(&self) -> bool {
        matches!(self.role, Role::Standby | Role::TakingOver(_))
    }

    /// Takes a prediction seen on the channel (only older generations' answers count).
    pub fn observe(&mut self, p: &Prediction) {
        if self.waiting() && p.generation < self.generation {
            self.old_last = Some(
                self.old_last
                    .map_or(p.track_sequence, |l| l.max(p.track_sequence)),
            );
        }
    }

    /// Notes a track sample published before this predictor subscribed.
    pub fn from_history(&mut self, track_sequence: u64) {
        self.history_end = self.history_end.max(track_sequence + 1);
    }

    /// Takes a swap order (orders for other generations are ignored).
    pub fn order(&mut self, o: &SwapOrder) {
        let h = o.handover_sequence;
        match (self.role, o.phase) {
            (Role::Standby, SWAP_PHASE_HAND_OVER) if o.new_generation == self.generation => {
                self.role = Role::TakingOver(h)
            }
            (Role::Standby | Role::TakingOver(_), SWAP_PHASE_RETIRED)
                if o.new_generation == self.generation =>
            {
                // H is the supervisor's view of the track; the old one may have answered past
                // it before this one watched (a stale view) or after (a late order).
                let from = self
                    .old_last
                    .map_or(h, |l| h.max(l + 1))
                    .max(self.history_end);
                self.released
                    .extend(self.held.drain(..).filter(|p| p.track_sequence >= from));
                self.role = Role::Serving(from);
            }
            (Role::Serving(from), SWAP_PHASE_HAND_OVER)
                if o.old_generation == self.generation && o.new_generation > self.generation =>
            {
                self.role = Role::Retiring(from, h);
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
            Role::Standby | Role::TakingOver(_) => {
                if self.held.len() == HELD {
                    self.held.pop_front();
                }
                self.held.push_back(p);
                None
            }
            Role::Retiring(from, h) if p.track_sequence < h => {
                if p.track_sequence + 1 >= h {
                    self.done = true;
                }
                (p.track_sequence >= from).then_some(p)
            }
            Role::Retiring(..) => {
                self.done = true;
                None
            }
        }
    }

    /// Held answers released by the order, to publish now (before any newer answer).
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
        Prediction {
            track_sequence: seq,
            ..Prediction::default()
        }
    }

    fn order(old: u32, new: u32, h: u64) -> SwapOrder {
        SwapOrder {
            old_generation: old,
            new_generation: new,
            handover_sequence: h,
            phase: SWAP_PHASE_HAND_OVER,
            ..SwapOrder::default()
        }
    }

    fn retired(old: u32, new: u32, h: u64) -> SwapOrder {
        SwapOrder {
            phase: SWAP_PHASE_RETIRED,
            ..order(old, new, h)
        }
    }

    fn gen_p(generation: u32, seq: u64) -> Prediction {
        Prediction {
            generation,
            ..p(seq)
        }
    }

    #[test]
    fn old_and_new_together_answer_every_sample_exactly_once() {
        let (mut old, mut new) = (Handover::new(0, false), Handover::new(1, true));
        let mut published = vec![];
        let step = |old: &mut Handover, new: &mut Handover, seq: u64, published: &mut Vec<u64>| {
            if !old.done()
                && let Some(x) = old.answer(gen_p(0, seq))
            {
                new.observe(&x);
                published.push(x.track_sequence);
            }
            published.extend(new.answer(gen_p(1, seq)).map(|x| x.track_sequence));
        };
        for seq in 0..10 {
            step(&mut old, &mut new, seq, &mut published);
        }
        // Hand over at 14: both are told; the new one holds until the old one has exited.
        old.order(&order(0, 1, 14));
        new.order(&order(0, 1, 14));
        assert!(new.release().is_empty());
        for seq in 10..20 {
            step(&mut old, &mut new, seq, &mut published);
        }
        assert!(old.done());
        new.order(&retired(0, 1, 14));
        published.extend(new.release().iter().map(|x| x.track_sequence));
        for seq in 20..25 {
            step(&mut old, &mut new, seq, &mut published);
        }
        assert_eq!(
            published,
            (0..25).collect::<Vec<_>>(),
            "in order, each once"
        );
    }

    #[test]
    fn an_order_that_reaches_the_old_predictor_late_makes_no_double_answer() {
        let (mut old, mut new) = (Handover::new(2, false), Handover::new(3, true));
        let mut published = vec![];
        new.order(&order(2, 3, 105));
        // The old one has not read its order yet: it answers 100..108, past H = 105.
        for seq in 100..108 {
            let x = old.answer(gen_p(2, seq)).expect("serving");
            new.observe(&x);
            published.push(x.track_sequence);
            assert!(
                new.answer(gen_p(3, seq)).is_none(),
                "held until the old one exits"
            );
        }
        old.order(&order(2, 3, 105));
        assert!(old.answer(gen_p(2, 108)).is_none() && old.done());
        assert!(new.answer(gen_p(3, 108)).is_none());
        new.order(&retired(2, 3, 105));
        published.extend(new.release().iter().map(|x| x.track_sequence));
        published.extend(new.answer(gen_p(3, 109)).map(|x| x.track_sequence));
        assert_eq!(
            published,
            (100..110).collect::<Vec<_>>(),
            "108 and 109 from the new one, nothing twice"
        );
    }

    #[test]
    fn samples_answered_before_the_standby_subscribed_are_never_answered_again() {
        // The supervisor's H (50) lags: the old one answered up to 59 before the standby
        // subscribed (history), then 60..62 while watched.
        let mut new = Handover::new(1, true);
        for seq in 40..60 {
            new.from_history(seq);
            assert!(new.answer(p(seq)).is_none());
        }
        for seq in 60..63 {
            new.observe(&gen_p(0, seq));
            assert!(new.answer(p(seq)).is_none());
        }
        new.order(&order(0, 1, 50));
        assert!(new.answer(p(63)).is_none());
        new.order(&retired(0, 1, 50));
        let r: Vec<u64> = new.release().iter().map(|x| x.track_sequence).collect();
        assert_eq!(r, vec![63]);
    }

    #[test]
    fn a_predictor_swapped_out_while_catching_up_never_answers_below_its_takeover() {
        // Generation 1 took over at 634 but is still replaying its history (0, 1, …) when the
        // next swap hands over at 640: those history samples were answered long ago.
        let mut h = Handover::new(1, true);
        h.order(&order(0, 1, 634));
        h.order(&retired(0, 1, 634));
        h.order(&order(1, 2, 640));
        assert!(h.answer(p(0)).is_none() && h.answer(p(1)).is_none());
        assert!(h.answer(p(634)).is_some() && h.answer(p(639)).is_some());
        assert!(h.done());
    }

    #[test]
    fn an_idle_hand_over_releases_from_the_handover_sequence() {
        let mut new = Handover::new(3, true);
        for seq in 100..110 {
            assert!(new.answer(p(seq)).is_none());
        }
        new.order(&order(2, 3, 105));
        new.order(&retired(2, 3, 105));
        let r: Vec<u64> = new.release().iter().map(|x| x.track_sequence).collect();
        assert_eq!(
            r,
            (105..110).collect::<Vec<_>>(),
            "no old answer seen: H bounds what was answered"
        );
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
