//! Which throws each of setup's folds holds out: every k-th throw, or whole recordings (how a
//! predictor does on a session it was not fitted on: the camera's roll and lens differ a little
//! between sessions). A throw is known by its trajectory id, the same in its full-rate track
//! and in every sampling's labels, so a fold holds out the same throws of each list.

use std::collections::HashMap;

/// How the throws are split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FoldBy {
    /// One fold per recording (or track file).
    Recording,
    /// Every k-th throw, in session order.
    Throw,
}

impl FoldBy {
    /// The word setup.json and the progress lines use.
    pub(super) fn as_str(&self) -> &'static str {
        match self {
            FoldBy::Recording => "recording",
            FoldBy::Throw => "throw",
        }
    }
}

/// The fold of every throw.
#[derive(Debug, Clone)]
pub(super) struct Folds {
    k: usize,
    by: FoldBy,
    of: HashMap<u32, usize>,
}

impl Folds {
    /// Every k-th of the throws `ids` (in session order) in fold `i % k`.
    pub(super) fn by_throw(ids: &[u32], k: usize) -> Self {
        Folds {
            k,
            by: FoldBy::Throw,
            of: ids.iter().enumerate().map(|(i, &id)| (id, i % k)).collect(),
        }
    }

    /// One fold per recording, `source(id)` giving a throw's: None when there are fewer than
    /// two recordings, or a fold would hold out fewer than `min_held` throws or keep fewer
    /// than `min_rest` to fit on.
    pub(super) fn by_recording(
        ids: &[u32],
        source: impl Fn(u32) -> u32,
        (min_held, min_rest): (usize, usize),
    ) -> Option<Self> {
        let mut sources: Vec<u32> = ids.iter().map(|&id| source(id)).collect();
        sources.sort_unstable();
        sources.dedup();
        let rank = |s: u32| sources.binary_search(&s).unwrap_or(0);
        let of: HashMap<u32, usize> = ids.iter().map(|&id| (id, rank(source(id)))).collect();
        let k = sources.len();
        let held: Vec<usize> = (0..k)
            .map(|f| of.values().filter(|&&v| v == f).count())
            .collect();
        let fits = held
            .iter()
            .all(|&h| h >= min_held && ids.len() - h >= min_rest);
        (k >= 2 && fits).then_some(Folds {
            k,
            by: FoldBy::Recording,
            of,
        })
    }

    /// How many folds.
    pub(super) fn len(&self) -> usize {
        self.k
    }

    /// How they were made.
    pub(super) fn by(&self) -> FoldBy {
        self.by
    }

    /// Whether fold `f` holds out the throw `id`. A throw labelled at some samplings only, and
    /// so not among the session's throws, is placed by its id.
    fn holds_out(&self, id: u32, f: usize) -> bool {
        self.of.get(&id).copied().unwrap_or(id as usize % self.k) == f
    }

    /// `items` split for fold `f`: (the rest, the held-out), `id` naming each item's throw.
    pub(super) fn split<T: Clone>(
        &self,
        items: &[T],
        id: impl Fn(&T) -> u32,
        f: usize,
    ) -> (Vec<T>, Vec<T>) {
        let (mut rest, mut held) = (vec![], vec![]);
        for item in items {
            if self.holds_out(id(item), f) {
                held.push(item.clone())
            } else {
                rest.push(item.clone())
            }
        }
        (rest, held)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_throw_is_held_out_in_exactly_one_fold() {
        let ids: Vec<u32> = (0..10).map(|i| 7 + 3 * i).collect();
        let folds = Folds::by_throw(&ids, 4);
        let mut seen = vec![];
        for f in 0..4 {
            let (rest, held) = folds.split(&ids, |&i| i, f);
            assert_eq!(rest.len() + held.len(), 10);
            assert!(held.iter().all(|i| !rest.contains(i)));
            seen.extend(held);
        }
        seen.sort();
        assert_eq!(seen, ids);
        assert_eq!(folds.split(&ids, |&i| i, 1).1, vec![10, 22, 34]);
    }

    #[test]
    fn recordings_are_held_out_whole_and_the_same_throws_in_every_list() {
        // Two recordings (ids offset by 100 000) of 3 and 2 throws; a label list that lacks
        // one throw still holds out the same throws as the tracks.
        let ids = [1, 2, 3, 100_001, 100_002];
        let folds = Folds::by_recording(&ids, |id| id / 100_000, (2, 2)).expect("two recordings");
        assert_eq!((folds.len(), folds.by()), (2, FoldBy::Recording));
        assert_eq!(folds.split(&ids, |&i| i, 1).1, vec![100_001, 100_002]);
        let labels = [1, 3, 100_002];
        assert_eq!(folds.split(&labels, |&i| i, 0), (vec![100_002], vec![1, 3]));
        // One recording, one too small to hold out, or one leaving too few to fit on, is no
        // split by recording.
        assert!(Folds::by_recording(&[1, 2, 3], |id| id / 100_000, (2, 1)).is_none());
        assert!(Folds::by_recording(&ids, |id| id / 100_000, (3, 1)).is_none());
        assert!(Folds::by_recording(&ids, |id| id / 100_000, (2, 3)).is_none());
    }
}
