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
    /// Indexes `points` after the points at `changed` were written (added or replaced)
    /// since the last call; a search may keep what stays true.
    fn update(&mut self, points: &[[f64; K]], changed: &[usize]) {
        let _ = changed;
        self.rebuild(points);
    }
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
/// the earlier query `q₀`, every other point is at least `R − ‖q − q₀‖` from `q`, so if
/// the `k`-th nearest candidate is closer than that, the candidates hold the `k` nearest
/// points. Between a planner's sweeps the state at one time step moves little (from one
/// time step to the next it moves too far: tried, no query was answered so).
///
/// An anchor outlives [`NeighbourSearch::update`]s for `RECENT_VERSIONS` of them: its
/// candidates that were not written since, together with the points written since that
/// lie within `R − ‖q − q₀‖` of `q` (from a small tree of the recent points), hold every
/// point nearer than that, so the same proof holds. A learning run queries its
/// reference's states in every episode's first roll-out, on data that changed by one
/// episode's roll-outs.
///
/// Each slot keeps its [`ANCHOR_WAYS`] most recently used searches (a line search's trials
/// and the trajectory they leave from). Among points at equal distance the lower index
/// wins, as in [`Exhaustive`]. The anchors are kept per thread, and change no answer, so
/// any number of threads finds the same neighbours.
pub struct Anchored<S> {
    inner: S,
    candidates: usize,
    /// Tells this search's anchors from any other's.
    family: u64,
    /// The number of updates so far.
    version: u64,
    /// The version at which each point was last written.
    written: Vec<u64>,
    /// The points written in the last [`RECENT_VERSIONS`] versions, by version.
    recent: std::collections::VecDeque<(u64, Vec<usize>)>,
    /// A tree of those points (`recent_index[j]` is the point of its item `j`).
    recent_tree: Option<kiddo::ImmutableKdTree<f64, K_MAX>>,
    recent_index: Vec<usize>,
}

/// The updates an anchor outlives.
pub const RECENT_VERSIONS: u64 = 4;

/// The dimension of the recent points' tree (the planner's states; other dimensions keep
/// their anchors for one version only).
const K_MAX: usize = 8;

/// A full search kept for its slot: the search and version it was made on, its query, its
/// candidates (by index, with their coordinates one after another) and the squared
/// distance within which they hold every point.
#[derive(Default)]
struct Anchor {
    family: u64,
    version: u64,
    /// When this slot last used it (a count of the slot's searches).
    used: u64,
    query: Vec<f64>,
    candidates: Vec<usize>,
    coordinates: Vec<f64>,
    radius2: f64,
}

impl Anchor {
    /// Makes this the anchor of `(family, version)` at `q` with the candidates `near` (by
    /// index), which hold every point within `radius2` of `q`.
    fn set<const K: usize>(
        &mut self,
        (family, version): (u64, u64),
        q: &[f64; K],
        near: &[(usize, f64)],
        points: &[[f64; K]],
        radius2: f64,
    ) {
        self.family = family;
        self.version = version;
        self.query.clear();
        self.query.extend_from_slice(q);
        self.candidates.clear();
        self.candidates.extend(near.iter().map(|p| p.0));
        self.coordinates.clear();
        for p in near {
            self.coordinates.extend_from_slice(&points[p.0]);
        }
        self.radius2 = radius2;
    }

    /// The `k` nearest points to `q` in `out` (by index) if the candidates prove them so.
    fn answer<const K: usize>(
        &self,
        q: &[f64; K],
        k: usize,
        out: &mut Vec<(usize, f64)>,
        distances: &mut Vec<f64>,
    ) -> bool {
        let reach = self.radius2.sqrt() - squared_distance(&self.query, q).sqrt();
        if reach <= 0.0 || self.candidates.len() < k {
            return false;
        }
        distances.clear();
        distances.extend(
            self.coordinates
                .chunks_exact(K)
                .map(|p| squared_distance(p, q)),
        );
        out.clear();
        out.extend(
            self.candidates
                .iter()
                .copied()
                .zip(distances.iter().copied()),
        );
        out.select_nth_unstable_by(k - 1, by_distance);
        let kth = out[k - 1];
        if kth.1 >= reach * reach {
            return false;
        }
        // The `k` smallest by (distance, index) are those not after the k-th; the
        // candidates are in index order, and so is the answer.
        out.clear();
        out.extend(
            self.candidates
                .iter()
                .copied()
                .zip(distances.iter().copied())
                .filter(|p| by_distance(p, &kth) != std::cmp::Ordering::Greater),
        );
        true
    }
}

/// A thread's anchors, [`ANCHOR_WAYS`] per slot, and a buffer of distances.
#[derive(Default)]
struct Anchors {
    ways: Vec<Anchor>,
    distances: Vec<f64>,
    /// Points for a carried-over anchor.
    near: Vec<(usize, f64)>,
}

thread_local! {
    static ANCHORS: std::cell::RefCell<Anchors> = std::cell::RefCell::new(Anchors::default());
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
            family: NEXT_INDEX_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            version: 0,
            written: Vec::new(),
            recent: std::collections::VecDeque::new(),
            recent_tree: None,
            recent_index: Vec::new(),
        }
    }

    /// `anchor` carried over to this version, if it can be: its candidates not written
    /// since, and the points written since within `reach` of `q`, hold every point within
    /// `reach` of `q`; then it becomes an anchor of this version at `q` with that radius.
    fn carry<const K: usize>(
        &self,
        anchor: &mut Anchor,
        points: &[[f64; K]],
        q: &[f64; K],
        near: &mut Vec<(usize, f64)>,
    ) -> bool {
        let reach = anchor.radius2.sqrt() - squared_distance(&anchor.query, q).sqrt();
        if K != K_MAX || reach <= 0.0 || anchor.version + RECENT_VERSIONS < self.version {
            return false;
        }
        if self.recent_tree.is_none() && !self.recent_index.is_empty() {
            return false;
        }
        let since = anchor.version;
        near.clear();
        near.extend(
            anchor
                .candidates
                .iter()
                .filter(|&&i| self.written[i] <= since)
                .map(|&i| (i, squared_distance(&points[i], q))),
        );
        let reach2 = reach * reach;
        if let Some(tree) = &self.recent_tree {
            let mut qk = [0.0; K_MAX];
            qk.copy_from_slice(q);
            // Widened against the tree's own rounding; our distances decide.
            tree.query(&qk)
                .within::<kiddo::SquaredEuclidean<f64>>(reach2 * (1.0 + 1e-9) + f64::MIN_POSITIVE)
                .unsorted()
                .visit(|nb| {
                    let i = self.recent_index[nb.item as usize];
                    if self.written[i] > since {
                        near.push((i, squared_distance(&points[i], q)));
                    }
                });
        }
        near.retain(|p| p.1 < reach2);
        near.sort_unstable_by_key(|p| p.0);
        near.dedup_by_key(|p| p.0);
        anchor.set((self.family, self.version), q, near, points, reach2);
        true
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
        self.family = NEXT_INDEX_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.version = 0;
        self.written.clear();
        self.written.resize(points.len(), 0);
        self.recent.clear();
        self.recent_tree = None;
        self.recent_index.clear();
    }

    fn update(&mut self, points: &[[f64; K]], changed: &[usize]) {
        self.inner.rebuild(points);
        self.version += 1;
        self.written.resize(points.len(), 0);
        for &i in changed {
            self.written[i] = self.version;
        }
        self.recent.push_back((self.version, changed.to_vec()));
        while self
            .recent
            .front()
            .is_some_and(|r| r.0 + RECENT_VERSIONS <= self.version)
        {
            self.recent.pop_front();
        }
        // The points whose latest write is recent, each once.
        self.recent_index.clear();
        for (v, idx) in &self.recent {
            self.recent_index
                .extend(idx.iter().copied().filter(|&i| self.written[i] == *v));
        }
        // A tree as large as the index would not pay: such anchors are not carried.
        self.recent_tree = (K == K_MAX
            && !self.recent_index.is_empty()
            && self.recent_index.len() <= points.len() / 2)
            .then(|| {
                let pts: Vec<[f64; K_MAX]> = self
                    .recent_index
                    .iter()
                    .map(|&i| std::array::from_fn(|j| points[i][j]))
                    .collect();
                kiddo::ImmutableKdTree::new_from_slice(&pts).ok()
            })
            .flatten();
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
            let Anchors {
                ways,
                distances,
                near,
            } = anchors;
            if ways.len() < (slot + 1) * ANCHOR_WAYS {
                ways.resize_with((slot + 1) * ANCHOR_WAYS, Anchor::default);
            }
            let here = slot * ANCHOR_WAYS;
            let clock = ways[here..here + ANCHOR_WAYS]
                .iter()
                .map(|a| a.used)
                .max()
                .unwrap_or(0)
                + 1;
            for a in &mut ways[here..here + ANCHOR_WAYS] {
                if a.family != self.family {
                    continue;
                }
                if a.version != self.version && !self.carry(a, points, q, near) {
                    continue;
                }
                if a.answer(q, k, out, distances) {
                    a.used = clock;
                    return;
                }
            }
            self.inner.nearest(points, q, self.candidates, out);
            // The way used longest ago (or another search's) makes room.
            let a = ways[here..here + ANCHOR_WAYS]
                .iter_mut()
                .min_by_key(|a| if a.family == self.family { a.used } else { 0 })
                .expect("at least one way");
            a.used = clock;
            let radius2 = out.iter().map(|p| p.1).fold(0.0, f64::max);
            a.set((self.family, self.version), q, out, points, radius2);
            keep_nearest(out, k);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A search that counts how often it is asked.
    struct Counting<'a>(Exhaustive, &'a std::sync::atomic::AtomicUsize);

    impl<const K: usize> NeighbourSearch<K> for Counting<'_> {
        fn rebuild(&mut self, _points: &[[f64; K]]) {}

        fn nearest(&self, p: &[[f64; K]], q: &[f64; K], k: usize, out: &mut Vec<(usize, f64)>) {
            self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            NeighbourSearch::<K>::nearest(&self.0, p, q, k, out);
        }
    }

    /// Anchors carried over updates that add points and overwrite old ones (a learning
    /// run's episodes, as a first-in-first-out buffer) still find exactly what the
    /// exhaustive search finds, while searching in full far less often than once a query;
    /// anchors older than [`RECENT_VERSIONS`] updates are not used.
    #[test]
    fn anchors_carried_over_updates_find_the_same_neighbours() {
        let mut rng = crate::rng::stream(8, &[]);
        let (slots, capacity) = (40, 6000);
        // One roll-out: a noisy curve through 8-D, one point per slot.
        let mut rollout = |spread: f64| -> Vec<[f64; 8]> {
            let offset: [f64; 8] = std::array::from_fn(|_| spread * rng.normal());
            (0..slots)
                .map(|t| {
                    let s = t as f64 * 0.08;
                    std::array::from_fn(|j| {
                        (s * (1.0 + j as f64 * 0.3)).sin() + offset[j] + 0.02 * rng.normal()
                    })
                })
                .collect()
        };
        let mut points: Vec<[f64; 8]> = Vec::new();
        while points.len() < capacity {
            points.extend(rollout(0.3));
        }
        points.truncate(capacity);
        let full = std::sync::atomic::AtomicUsize::new(0);
        let mut anchored = Anchored::new(Counting(Exhaustive, &full), 64);
        anchored.rebuild(&points);
        let reference = rollout(0.0);
        let (mut want, mut got) = (Vec::new(), Vec::new());
        let mut next = 0;
        let episodes = 12;
        for episode in 0..episodes {
            // Each episode queries the reference, then trials near it, as a plan does.
            for trial in 0..3 {
                for (slot, r) in reference.iter().enumerate() {
                    let q: [f64; 8] = std::array::from_fn(|j| r[j] + 1e-3 * trial as f64);
                    Exhaustive.nearest(&points, &q, 32, &mut want);
                    anchored.nearest_at(slot, &points, &q, 32, &mut got);
                    assert_eq!(want, got, "episode {episode}, trial {trial}, slot {slot}");
                }
            }
            // Then its roll-outs enter the buffer, the oldest points leaving.
            let mut changed = Vec::new();
            for _ in 0..5 {
                for p in rollout(0.1) {
                    points[next] = p;
                    changed.push(next);
                    next = (next + 1) % capacity;
                }
            }
            anchored.update(&points, &changed);
        }
        let searched = full.load(std::sync::atomic::Ordering::Relaxed);
        assert!(searched >= slots, "{searched}");
        // Without carrying, each episode would search every slot in full at least once.
        assert!(
            searched < 2 * slots,
            "{searched} full searches of {} queries",
            slots * episodes * 3
        );
        // An anchor older than RECENT_VERSIONS updates is searched anew.
        let before = full.load(std::sync::atomic::Ordering::Relaxed);
        for _ in 0..=RECENT_VERSIONS {
            anchored.update(&points, &[]);
        }
        anchored.nearest_at(0, &points, &reference[0], 32, &mut got);
        Exhaustive.nearest(&points, &reference[0], 32, &mut want);
        assert_eq!(want, got);
        assert_eq!(full.load(std::sync::atomic::Ordering::Relaxed), before + 1);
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
