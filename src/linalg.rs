//! Small dense solves on statically sized matrices, allocation-free.
//!
//! nalgebra's LU needs type-level dimension bounds that generic const-size code cannot
//! name; [`Lu`] is a plain LU with partial pivoting for the planner's `(I + P Q)` solves.
//! [`Cholesky`] is nalgebra's Cholesky factorisation and solves, operation for operation
//! (the same numbers to the bit, test), on fixed-size loops instead of dynamic views.
//! [`mul`] and [`tr_mul`] are nalgebra's products in the same order of operations,
//! inlined into the planner's Riccati pass. With AVX (`make`'s build), products whose rows
//! come in fours and a 4 × 4 factor's solves against four or more columns run on its
//! registers, each lane the same operations as the loops (module `avx`).

use nalgebra::SMatrix;

/// `a b`, every entry summed as nalgebra's product sums it: `Σ_k a_ik b_kj` with `k` in
/// order from the first product (no fused multiply-adds: the same numbers, test
/// `products_are_nalgebras_to_the_bit`), on loops the compiler unrolls and vectorises;
/// with AVX and `R` a multiple of 4, four rows to a register (`avx::mul_rows_into`).
#[inline(always)]
pub fn mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let mut out = SMatrix::<f64, R, C>::zeros();
    mul_rows_into(a, b, 0, &mut out);
    out
}

/// The rows `from..R` of [`mul`]`(a, b)` written into `out`, each entry [`mul`]'s sum; the
/// rows above `from` left as they are (the lower half of a product with a second-order
/// plant's Jacobian, whose upper half is known).
#[inline(always)]
pub fn mul_rows_into<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
    from: usize,
    out: &mut SMatrix<f64, R, C>,
) {
    if K == 0 {
        for j in 0..C {
            for i in from..R {
                out[(i, j)] = 0.0;
            }
        }
        return;
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    if R.is_multiple_of(4) && from.is_multiple_of(4) && from <= R {
        avx::mul_rows_into(a, b, from, out);
        return;
    }
    for j in 0..C {
        let b0 = b[(0, j)];
        for i in from..R {
            out[(i, j)] = a[(i, 0)] * b0;
        }
        for k in 1..K {
            let bkj = b[(k, j)];
            for i in from..R {
                out[(i, j)] += a[(i, k)] * bkj;
            }
        }
    }
}

/// [`mul_rows_into`] on AVX registers.
#[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
mod avx {
    use nalgebra::SMatrix;
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_broadcast_sd, _mm256_loadu_pd, _mm256_mul_pd,
        _mm256_storeu_pd,
    };

    /// [`super::Cholesky::solve`] of four columns at once for a 4 × 4 factor: the columns
    /// `x[0..16]` (four rows each) transposed into one register a row, the forward and
    /// backward substitutions made on the registers in the order of operations of
    /// `Cholesky::substitute` (each lane one column's numbers), transposed back.
    ///
    /// # Safety
    /// `l` points to the 16 numbers of the factor and `x` to 16 writable numbers, both
    /// column by column; AVX is enabled (the `cfg` above).
    #[inline(always)]
    pub unsafe fn solve4(l: *const f64, x: *mut f64) {
        use std::arch::x86_64::{
            _mm256_div_pd, _mm256_permute2f128_pd, _mm256_set1_pd, _mm256_setzero_pd,
            _mm256_sub_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd, _mm256_xor_pd,
        };
        // SAFETY: the caller's promise.
        unsafe {
            let lk = |k: usize, i: usize| _mm256_set1_pd(*l.add(4 * i + k));
            let transpose = |c: [__m256d; 4]| {
                let t0 = _mm256_unpacklo_pd(c[0], c[1]);
                let t1 = _mm256_unpackhi_pd(c[0], c[1]);
                let t2 = _mm256_unpacklo_pd(c[2], c[3]);
                let t3 = _mm256_unpackhi_pd(c[2], c[3]);
                [
                    _mm256_permute2f128_pd::<0x20>(t0, t2),
                    _mm256_permute2f128_pd::<0x20>(t1, t3),
                    _mm256_permute2f128_pd::<0x31>(t0, t2),
                    _mm256_permute2f128_pd::<0x31>(t1, t3),
                ]
            };
            let mut r = transpose([0, 1, 2, 3].map(|m| _mm256_loadu_pd(x.add(4 * m))));
            let sign = _mm256_set1_pd(-0.0);
            // L Y = X: `c = x_i / l_ii`, then `x_k += -c l_ki` below it.
            for i in 0..4 {
                let c = _mm256_div_pd(r[i], lk(i, i));
                r[i] = c;
                let neg = _mm256_xor_pd(c, sign);
                for (k, rk) in r.iter_mut().enumerate().skip(i + 1) {
                    *rk = _mm256_add_pd(*rk, _mm256_mul_pd(neg, lk(k, i)));
                }
            }
            // Lᵀ X = Y: `x_i = (x_i − Σ_{k>i} l_ki x_k) / l_ii`, the sum from 0 in k's order.
            for i in (0..4).rev() {
                let mut dot = _mm256_setzero_pd();
                for (k, rk) in r.iter().enumerate().skip(i + 1) {
                    dot = _mm256_add_pd(dot, _mm256_mul_pd(lk(k, i), *rk));
                }
                r[i] = _mm256_div_pd(_mm256_sub_pd(r[i], dot), lk(i, i));
            }
            let c = transpose(r);
            for (m, col) in c.iter().enumerate() {
                _mm256_storeu_pd(x.add(4 * m), *col);
            }
        }
    }

    /// The rows `from..R` of `a b`, for `R` and `from` multiples of 4 and `K > 0`: each
    /// column four rows to a register, `a_{·0} b_0j` first and then `+ a_{·k} b_kj` for
    /// `k` in order, a multiply and an add each (never fused): every entry
    /// [`super::mul`]'s sum. Two blocks of four run side by side, so that their sums'
    /// additions overlap (about twice the speed of the compiler's loops on 8 × 8 × 8).
    #[inline(always)]
    pub fn mul_rows_into<const R: usize, const K: usize, const C: usize>(
        a: &SMatrix<f64, R, K>,
        b: &SMatrix<f64, K, C>,
        from: usize,
        out: &mut SMatrix<f64, R, C>,
    ) {
        assert!(R.is_multiple_of(4) && from.is_multiple_of(4) && from <= R && K > 0);
        let (ap, bp, op) = (a.as_ptr(), b.as_ptr(), out.as_mut_ptr());
        let blocks = (R - from) / 4;
        let tiles = C * blocks;
        // Tile `t`: the rows `r..r + 4` of column `j`.
        let place = |t: usize| (t / blocks, from + 4 * (t % blocks));
        // SAFETY: the matrices are stored column by column, `R × K`, `K × C` and `R × C`
        // contiguous numbers; every tile has `r + 3 < R` and `j < C`, and `k < K`, so
        // every load and store is inside them (the assertion above). AVX is enabled at
        // compile time (the `cfg` above).
        unsafe {
            let term = |j: usize, r: usize, k: usize| {
                _mm256_mul_pd(
                    _mm256_loadu_pd(ap.add(R * k + r)),
                    _mm256_broadcast_sd(&*bp.add(K * j + k)),
                )
            };
            let mut t = 0;
            while t + 1 < tiles {
                let ((j0, r0), (j1, r1)) = (place(t), place(t + 1));
                let (mut x, mut y): (__m256d, __m256d) = (term(j0, r0, 0), term(j1, r1, 0));
                for k in 1..K {
                    x = _mm256_add_pd(x, term(j0, r0, k));
                    y = _mm256_add_pd(y, term(j1, r1, k));
                }
                _mm256_storeu_pd(op.add(R * j0 + r0), x);
                _mm256_storeu_pd(op.add(R * j1 + r1), y);
                t += 2;
            }
            if t < tiles {
                let (j, r) = place(t);
                let mut x = term(j, r, 0);
                for k in 1..K {
                    x = _mm256_add_pd(x, term(j, r, k));
                }
                _mm256_storeu_pd(op.add(R * j + r), x);
            }
        }
    }
}

/// `aᵀ b` as nalgebra's `a.transpose() * b` (not its `tr_mul`, whose sums are dot
/// products in another order).
#[inline(always)]
pub fn tr_mul<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, K, R>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    mul(&a.transpose(), b)
}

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

/// The Cholesky factor `L` of a symmetric positive definite matrix (`G = L Lᵀ`), computed
/// and applied in the order of `nalgebra::Cholesky` (`new`, `solve`, `inverse`).
#[derive(Clone, Copy, Debug)]
pub struct Cholesky<const N: usize> {
    l: SMatrix<f64, N, N>,
}

impl<const N: usize> Cholesky<N> {
    /// Factorises `g` (its lower triangle); `None` when a pivot is zero, negative or NaN.
    #[inline]
    pub fn new(g: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut l = *g;
        for j in 0..N {
            for k in 0..j {
                let f = -l[(j, k)];
                for i in j..N {
                    l[(i, j)] += f * l[(i, k)];
                }
            }
            let d = l[(j, j)];
            // As nalgebra's `try_sqrt` after its zero check: zero, negative and NaN fail.
            if d.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                return None;
            }
            let s = d.sqrt();
            l[(j, j)] = s;
            for i in (j + 1)..N {
                l[(i, j)] /= s;
            }
        }
        Some(Self { l })
    }

    /// Solves `G X = B` for every column of `B`: `L Y = B` forwards, then `Lᵀ X = Y`; with
    /// AVX and `N = 4`, four columns at a time (`avx::solve4`).
    #[inline]
    pub fn solve<const M: usize>(&self, b: &SMatrix<f64, N, M>) -> SMatrix<f64, N, M> {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
        if N == 4 && M >= 4 {
            let mut x = *b;
            let whole = M - M % 4;
            // SAFETY: `l` is 4 × 4 and `x` 4 × M, stored column by column; the blocks of
            // four columns from 0 to `whole` lie inside `x`.
            unsafe {
                for m in (0..whole).step_by(4) {
                    avx::solve4(self.l.as_ptr(), x.as_mut_ptr().add(4 * m));
                }
            }
            for m in whole..M {
                let col = SMatrix::<f64, N, 1>::from_fn(|i, _| x[(i, m)]);
                let col = self.substitute(col, |_| 0);
                for i in 0..N {
                    x[(i, m)] = col[i];
                }
            }
            return x;
        }
        self.substitute(*b, |_| 0)
    }

    /// `G⁻¹`: [`Self::solve`] of the identity, whose forward pass leaves column `m`'s
    /// first `m` entries at zero: they are skipped (a factor that exists is finite off its
    /// diagonal, so the skipped operations add `±0` to `+0` and `1`: the same numbers),
    /// except with AVX and `N = 4`, where all four columns go through `avx::solve4` at once.
    #[inline]
    pub fn inverse(&self) -> SMatrix<f64, N, N> {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
        if N == 4 {
            return self.solve(&SMatrix::<f64, N, N>::identity());
        }
        self.substitute(SMatrix::<f64, N, N>::identity(), |m| m)
    }

    /// `L Y = X` forwards, column `m` from its row `first(m)` (the rows above it stay as
    /// they are), then `Lᵀ X = Y`.
    #[inline]
    fn substitute<const M: usize>(
        &self,
        mut x: SMatrix<f64, N, M>,
        first: impl Fn(usize) -> usize,
    ) -> SMatrix<f64, N, M> {
        let l = &self.l;
        for m in 0..M {
            for i in first(m)..N {
                let c = x[(i, m)] / l[(i, i)];
                x[(i, m)] = c;
                for k in (i + 1)..N {
                    x[(k, m)] += -c * l[(k, i)];
                }
            }
            for i in (0..N).rev() {
                let mut dot = 0.0;
                for k in (i + 1)..N {
                    dot += l[(k, i)] * x[(k, m)];
                }
                x[(i, m)] = (x[(i, m)] - dot) / l[(i, i)];
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix3x2};

    /// [`mul`] and [`tr_mul`] give nalgebra's numbers bit for bit, signed zeros and all,
    /// at the planner's shapes.
    #[test]
    fn products_are_nalgebras_to_the_bit() {
        fn entry(r: &mut crate::rng::Rng) -> f64 {
            match (r.uniform() * 10.0) as u32 {
                0 => 0.0,
                1 => -0.0,
                2 => 1e100 * r.normal(),
                _ => r.normal(),
            }
        }
        fn check<const R: usize, const K: usize, const C: usize>(r: &mut crate::rng::Rng) {
            let a = SMatrix::<f64, R, K>::from_fn(|_, _| entry(r));
            let at = SMatrix::<f64, K, R>::from_fn(|_, _| entry(r));
            let b = SMatrix::<f64, K, C>::from_fn(|_, _| entry(r));
            let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(mul(&a, &b).as_slice()), bits((a * b).as_slice()));
            assert_eq!(
                bits(tr_mul(&at, &b).as_slice()),
                bits((at.transpose() * b).as_slice())
            );
        }
        let mut r = crate::rng::stream(5, &[]);
        for _ in 0..300 {
            check::<8, 8, 8>(&mut r);
            check::<8, 8, 4>(&mut r);
            check::<4, 8, 4>(&mut r);
            check::<4, 8, 8>(&mut r);
            check::<8, 4, 8>(&mut r);
            check::<8, 4, 4>(&mut r);
            check::<8, 8, 1>(&mut r);
            check::<4, 8, 1>(&mut r);
            check::<8, 4, 1>(&mut r);
            check::<4, 4, 8>(&mut r);
            check::<4, 4, 1>(&mut r);
            check::<2, 2, 1>(&mut r);
        }
    }

    #[test]
    fn solves_with_pivoting() {
        let g = Matrix3::new(0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0);
        let b = Matrix3x2::new(1.0, 0.0, 2.0, 1.0, -1.0, 4.0);
        let x = Lu::new(&g).unwrap().solve(&b);
        assert!((g * x - b).abs().max() < 1e-12);
        assert!(Lu::new(&Matrix3::<f64>::zeros()).is_none());
    }

    /// The same numbers as nalgebra's Cholesky, bit for bit, on random SPD matrices of
    /// the sizes the planner and the robot use (dense, and block-diagonal, whose inverses
    /// hold exact zeros), and the same refusals.
    #[test]
    fn cholesky_is_nalgebras_to_the_bit() {
        fn check<const N: usize>(r: &mut crate::rng::Rng) {
            let a = SMatrix::<f64, N, N>::from_fn(|_, _| r.normal());
            let mut g = a * a.transpose() + SMatrix::<f64, N, N>::identity() * (0.01 * r.uniform());
            if r.uniform() < 0.3 {
                // Uncoupled halves (each diagonal block of an SPD matrix is SPD).
                g = SMatrix::from_fn(|i, j| {
                    if (i < N / 2) == (j < N / 2) {
                        g[(i, j)]
                    } else {
                        0.0
                    }
                });
            }
            let b = SMatrix::<f64, N, 3>::from_fn(|_, _| r.normal());
            let (ours, theirs) = (Cholesky::new(&g).unwrap(), g.cholesky().unwrap());
            let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(ours.solve(&b).as_slice()),
                bits(theirs.solve(&b).as_slice())
            );
            assert_eq!(
                bits(ours.inverse().as_slice()),
                bits(theirs.inverse().as_slice())
            );
            let v = b.column(0).into_owned();
            assert_eq!(
                bits(ours.solve(&v).as_slice()),
                bits(theirs.solve(&v).as_slice())
            );
            // Four columns at a time and the rest one by one (the Riccati pass's `Q_ux`
            // has 8), zeros of both signs among them.
            let entry = |r: &mut crate::rng::Rng| match (r.uniform() * 8.0) as u32 {
                0 => 0.0,
                1 => -0.0,
                _ => r.normal(),
            };
            let b8 = SMatrix::<f64, N, 8>::from_fn(|_, _| entry(r));
            let b5 = SMatrix::<f64, N, 5>::from_fn(|_, _| entry(r));
            assert_eq!(
                bits(ours.solve(&b8).as_slice()),
                bits(theirs.solve(&b8).as_slice())
            );
            assert_eq!(
                bits(ours.solve(&b5).as_slice()),
                bits(theirs.solve(&b5).as_slice())
            );
        }
        let mut r = crate::rng::stream(3, &[]);
        for _ in 0..500 {
            check::<2>(&mut r);
            check::<4>(&mut r);
            check::<8>(&mut r);
        }
        for bad in [
            Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),
            Matrix3::zeros(),
            Matrix3::from_element(f64::NAN),
        ] {
            assert_eq!(Cholesky::new(&bad).is_none(), bad.cholesky().is_none());
        }
    }
}
