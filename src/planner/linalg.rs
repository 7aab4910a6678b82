//! Small dense solves on statically sized matrices, allocation-free.
//!
//! nalgebra's LU needs type-level dimension bounds that generic const-size code cannot
//! name; this is a plain LU with partial pivoting for the planner's `(I + P Q)` solves.

use nalgebra::SMatrix;

/// The LU factorisation `P G = L U` of a square matrix (L unit lower, U upper, packed).
#[derive(Clone, Copy, Debug)]
pub struct Lu<const N: usize> {
    lu: SMatrix<f64, N, N>,
    perm: [usize; N],
}

impl<const N: usize> Lu<N> {
    /// Factorises `g`; `None` when a pivot is zero or not finite.
    pub fn new(g: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut lu = *g;
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        for c in 0..N {
            let mut piv = c;
            let mut best = lu[(c, c)].abs();
            for r in (c + 1)..N {
                let v = lu[(r, c)].abs();
                if v > best {
                    best = v;
                    piv = r;
                }
            }
            if !(best > 0.0 && best.is_finite()) {
                return None;
            }
            if piv != c {
                lu.swap_rows(piv, c);
                perm.swap(piv, c);
            }
            let d = lu[(c, c)];
            for r in (c + 1)..N {
                let f = lu[(r, c)] / d;
                lu[(r, c)] = f;
                for k in (c + 1)..N {
                    lu[(r, k)] -= f * lu[(c, k)];
                }
            }
        }
        Some(Self { lu, perm })
    }

    /// Solves `G X = B` for every column of `B`.
    pub fn solve<const M: usize>(&self, b: &SMatrix<f64, N, M>) -> SMatrix<f64, N, M> {
        let mut x = SMatrix::<f64, N, M>::zeros();
        for r in 0..N {
            x.set_row(r, &b.row(self.perm[r]));
        }
        for m in 0..M {
            for r in 0..N {
                let mut s = x[(r, m)];
                for k in 0..r {
                    s -= self.lu[(r, k)] * x[(k, m)];
                }
                x[(r, m)] = s;
            }
            for r in (0..N).rev() {
                let mut s = x[(r, m)];
                for k in (r + 1)..N {
                    s -= self.lu[(r, k)] * x[(k, m)];
                }
                x[(r, m)] = s / self.lu[(r, r)];
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix3x2};

    #[test]
    fn solves_with_pivoting() {
        let g = Matrix3::new(0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0);
        let b = Matrix3x2::new(1.0, 0.0, 2.0, 1.0, -1.0, 4.0);
        let x = Lu::new(&g).unwrap().solve(&b);
        assert!((g * x - b).abs().max() < 1e-12);
        assert!(Lu::new(&Matrix3::<f64>::zeros()).is_none());
    }
}
