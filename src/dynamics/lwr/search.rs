//! The nearest points of a learned model's data to a query ([`NeighbourSearch`]), in the
//! kernel's scaled coordinates: every point's distance ([`Exhaustive`]), a k-d tree
//! ([`KdTree`]), and either one started from the searches made at the same planner time
//! step before ([`Anchored`]). All give the same points, ties to the lower index.

/// An [`Anchored`] search keeps this many times a fit's neighbours.
pub const ANCHOR_CANDIDATES: usize = 2;

/// The earlier searches an [`Anchored`] search keeps per slot.
pub const ANCHOR_WAYS: usize = 4;

/// The nearest points of a fixed set to a query, in the kernel's scaled coordinates.
pub trait NeighbourSearch<const K: usize>: Send + Sync {
    /// Indexes `points` (called whenever the data change).
    fn rebuild(&mut self, points: &[[f64; K]]);
    /// Writes to `out` the up to `k` points of `points` nearest to `q` as `(index,
    /// squared distance)`, sorted by index (ties in distance go to the lower index).
    fn nearest(&self, points: &[[f64; K]], q: &[f64; K], k: usize, out: &mut Vec<(usize, f64)>);
    /// [`NeighbourSearch::nearest`] for a query at `slot` (a planner's time step), where a
    /// search may reuse what it found at the same slot before; the same answer.
    fn nearest_at(
        &self,
        slot: usize,
        points: &[[f64; K]],
        q: &[f64; K],
        k: usize,
        out: &mut Vec<(usize, f64)>,
    ) {
        let _ = slot;
        self.nearest(points, q, k, out);
    }
}

fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The order of `(index, squared distance)` pairs: by distance, then by index.
fn by_distance(a: &(usize, f64), b: &(usize, f64)) -> std::cmp::Ordering {
    a.1.total_cmp(&b.1).then(a.0.cmp(&b.0))
}

/// The exhaustive search: every point's distance, then a selection of the nearest.
#[derive(Clone, Debug, Default)]
pub struct Exhaustive;

impl<const K: usize> NeighbourSearch<K> for Exhaustive {
    fn rebuild(&mut self, _points: &[[f64; K]]) {}

    fn nearest(&self, points: &[[f64; K]], q: &[f64; K], k: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        out.extend(
            points
                .iter()
                .enumerate()
                .map(|(i, p)| (i, squared_distance(p, q))),
        );
        keep_nearest(out, k);
    }
}

/// A k-d tree over the points (`kiddo`'s immutable tree), rebuilt when the data change.
#[derive(Default)]
pub struct KdTree<const K: usize> {
    tree: Option<kiddo::ImmutableKdTree<f64, K>>,
}

impl<const K: usize> NeighbourSearch<K> for KdTree<K> {
    fn rebuild(&mut self, points: &[[f64; K]]) {
        // Construction fails only on coordinates at `f64::MAX`, which no scaled state is.
        self.tree = kiddo::ImmutableKdTree::new_from_slice(points).ok();
    }

    fn nearest(&self, points: &[[f64; K]], q: &[f64; K], k: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        let (Some(tree), Some(n)) = (&self.tree, std::num::NonZero::new(k + 1)) else {
            return;
        };
        if k == 0 {
            return;
        }
        if k >= points.len() {
            out.extend((0..points.len()).map(|i| (i, squared_distance(&points[i], q))));
            return;
        }
        // The tree's k + 1 nearest, by our own distances: when the k-th is clearly nearer
        // than the (k + 1)-th they are the k nearest; otherwise (points at equal distance,
        // such as the many roll-outs' common start) every point as near as the k-th is
        // collected, and the lower indexes win, as in [`Exhaustive`].
        out.extend(
            tree.query(q)
                .nearest_n::<kiddo::SquaredEuclidean<f64>>(n)
                .unsorted()
                .execute()
                .into_iter()
                .map(|nb| {
                    let i = nb.item as usize;
                    (i, squared_distance(&points[i], q))
                }),
        );
        out.select_nth_unstable_by(k - 1, by_distance);
        let kth = out[k - 1].1;
        let next = out[k..].iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        if next - kth <= 1e-9 * kth.max(f64::MIN_POSITIVE) {
            let radius = kth * (1.0 + 1e-6) + f64::MIN_POSITIVE;
            out.clear();
            out.extend(
                tree.query(q)
                    .within::<kiddo::SquaredEuclidean<f64>>(radius)
                    .unsorted()
                    .execute()
                    .into_iter()
                    .map(|nb| {
                        let i = nb.item as usize;
                        (i, squared_distance(&points[i], q))
                    }),
            );
        }
        keep_nearest(out, k);
    }
}

/// A search that answers a query from the candidates of an earlier full search made at
/// the same slot (a planner's time step) when the triangle inequality proves the answer
/// the same: with `R` the distance of the farthest of the `candidates` nearest points of
/// the earlier query `q₀`, every other point is at least `R − ‖q − q₀‖` from `q`, so if the
/// `k`-th nearest candidate is closer than that, the candidates hold the `k` nearest
/// points. Between a planner's sweeps the state at one time step moves little. Each slot
/// keeps its [`ANCHOR_WAYS`] most recently used searches (a line search's trials and the
/// trajectory they leave from). Among points at equal distance the lower index wins, as in
/// [`Exhaustive`]. The anchors are kept per thread, and change no answer, so any number of
/// threads finds the same neighbours.
pub struct Anchored<S> {
    inner: S,
    candidates: usize,
    /// Tells this index's anchors from any other's (new at every rebuild).
    id: u64,
}

/// A full search kept for its slot: the index it was made on, its query, its candidates
/// and the squared distance of the farthest.
#[derive(Default)]
struct Anchor {
    id: u64,
    /// When this slot last used it (a count of the slot's searches).
    used: u64,
    query: Vec<f64>,
    candidates: Vec<usize>,
    radius2: f64,
}

thread_local! {
    static ANCHORS: std::cell::RefCell<Vec<Anchor>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Slots beyond this many are searched in full (a horizon longer than any task's).
const MAX_SLOTS: usize = 100_000;

/// Searches for more candidates than this are not kept (they would hold megabytes a slot).
const MAX_CANDIDATES: usize = 4096;

static NEXT_INDEX_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

impl<S> Anchored<S> {
    /// `inner`, keeping the `candidates` nearest points of each full search.
    pub fn new(inner: S, candidates: usize) -> Self {
        Self {
            inner,
            candidates,
            id: NEXT_INDEX_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        }
    }
}

/// Keeps in `out` its `k` smallest `(index, squared distance)` pairs by distance, then
/// index, sorted by index.
fn keep_nearest(out: &mut Vec<(usize, f64)>, k: usize) {
    if out.len() > k {
        if k > 0 {
            out.select_nth_unstable_by(k - 1, by_distance);
        }
        out.truncate(k);
    }
    out.sort_unstable_by_key(|p| p.0);
}

impl<S: NeighbourSearch<K>, const K: usize> NeighbourSearch<K> for Anchored<S> {
    fn rebuild(&mut self, points: &[[f64; K]]) {
        self.inner.rebuild(points);
        self.id = NEXT_INDEX_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }

    fn nearest(&self, points: &[[f64; K]], q: &[f64; K], k: usize, out: &mut Vec<(usize, f64)>) {
        self.inner.nearest(points, q, k, out);
    }

    fn nearest_at(
        &self,
        slot: usize,
        points: &[[f64; K]],
        q: &[f64; K],
        k: usize,
        out: &mut Vec<(usize, f64)>,
    ) {
        if k == 0
            || k >= self.candidates
            || self.candidates > MAX_CANDIDATES
            || points.len() <= self.candidates
            || slot >= MAX_SLOTS
        {
            self.inner.nearest(points, q, k, out);
            return;
        }
        ANCHORS.with_borrow_mut(|anchors| {
            if anchors.len() < (slot + 1) * ANCHOR_WAYS {
                anchors.resize_with((slot + 1) * ANCHOR_WAYS, Anchor::default);
            }
            let ways = &mut anchors[slot * ANCHOR_WAYS..(slot + 1) * ANCHOR_WAYS];
            let clock = ways.iter().map(|a| a.used).max().unwrap_or(0) + 1;
            for a in ways.iter_mut().filter(|a| a.id == self.id) {
                let shift = squared_distance(&a.query, q).sqrt();
                let reach = a.radius2.sqrt() - shift;
                if reach <= 0.0 {
                    continue;
                }
                out.clear();
                out.extend(
                    a.candidates
                        .iter()
                        .map(|&i| (i, squared_distance(&points[i], q))),
                );
                out.select_nth_unstable_by(k - 1, by_distance);
                if out[k - 1].1 < reach * reach {
                    a.used = clock;
                    keep_nearest(out, k);
                    return;
                }
            }
            self.inner.nearest(points, q, self.candidates, out);
            // The way used longest ago (or another index's) makes room.
            let a = ways
                .iter_mut()
                .min_by_key(|a| if a.id == self.id { a.used } else { 0 })
                .expect("at least one way");
            a.id = self.id;
            a.used = clock;
            a.query.clear();
            a.query.extend_from_slice(q);
            a.candidates.clear();
            a.candidates.extend(out.iter().map(|p| p.0));
            a.radius2 = out.iter().map(|p| p.1).fold(0.0, f64::max);
            keep_nearest(out, k);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A search that counts how often it is asked.
    struct Counting<'a>(Exhaustive, &'a std::sync::atomic::AtomicUsize);

    impl NeighbourSearch<2> for Counting<'_> {
        fn rebuild(&mut self, _points: &[[f64; 2]]) {}

        fn nearest(&self, p: &[[f64; 2]], q: &[f64; 2], k: usize, out: &mut Vec<(usize, f64)>) {
            self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            NeighbourSearch::<2>::nearest(&self.0, p, q, k, out);
        }
    }

    /// Points at equal distance (many copies of one start state) go to the lower index in
    /// every search, and the anchored search, asked along slowly moving trajectories,
    /// finds what the exhaustive one finds while searching in full only where it must.
    #[test]
    fn every_search_finds_the_same_neighbours_ties_included() {
        let mut rng = crate::rng::stream(5, &[]);
        let mut points: Vec<[f64; 2]> = (0..2000)
            .map(|_| [rng.normal(), 2.0 * rng.normal()])
            .collect();
        for i in 0..300 {
            points.insert(7 * i, [0.25, -0.5]);
        }
        let mut kd = KdTree::<2>::default();
        kd.rebuild(&points);
        let full = std::sync::atomic::AtomicUsize::new(0);
        let mut anchored = Anchored::new(Counting(Exhaustive, &full), 64);
        anchored.rebuild(&points);
        let (mut want, mut got) = (Vec::new(), Vec::new());
        let q = [0.25, -0.5];
        for k in [1, 32, 299, 300, 301] {
            Exhaustive.nearest(&points, &q, k, &mut want);
            kd.nearest(&points, &q, k, &mut got);
            assert_eq!(want, got, "k = {k}");
        }
        let (slots, sweeps) = (50, 10);
        for sweep in 0..sweeps {
            for slot in 0..slots {
                let t = slot as f64 * 0.05;
                let q = [t.sin() + 1e-3 * sweep as f64, t.cos() - 2e-3 * sweep as f64];
                Exhaustive.nearest(&points, &q, 32, &mut want);
                kd.nearest(&points, &q, 32, &mut got);
                assert_eq!(want, got);
                anchored.nearest_at(slot, &points, &q, 32, &mut got);
                assert_eq!(want, got, "slot {slot}, sweep {sweep}");
            }
        }
        let searched = full.load(std::sync::atomic::Ordering::Relaxed);
        assert!(searched >= slots, "{searched}");
        assert!(searched < slots * sweeps / 4, "{searched} full searches");
        // A rebuilt index forgets its anchors.
        anchored.rebuild(&points[..1000]);
        anchored.nearest_at(0, &points[..1000], &[0.0, 1.0], 32, &mut got);
        Exhaustive.nearest(&points[..1000], &[0.0, 1.0], 32, &mut want);
        assert_eq!(want, got);
    }
}
