//! The sparse RK4's Laplacian for a tree laid out as a binary heap (`Topology::tree`: follower i's
//! neighbours are its parent (i − 1)/2, then its children 2i + 1 and 2i + 2 where they exist; row
//! 0's are its children 1 and 2), without gathers.
//!
//! The slot passes fetch each row's neighbours by index, a gather per slot and row — at 1 000 and
//! 10 000 followers most of the tree's step. In a heap the indices are affine in pairs of rows:
//! rows 2q + 1 and 2q + 2 share the parent q, and row i's children are the contiguous pair at
//! 2i + 1. So the parent is a contiguous load (each value used by two consecutive rows) and the
//! children a contiguous load split into its even and odd elements. Measured (scale scenarios,
//! optimizer metrics, the builds alternated, two sittings): circle and grid trees of 1 000
//! followers 45–54 → 72–82 M follower-steps/s, of 10 000 47–50 → 60–68 M. Written as one loop
//! over the row pairs with indices (the compiler interleaves its stores; with the pairs as
//! `chunks_exact_mut(2)` it did not, and the pass stayed scalar: 1.1–1.3× only), and the parent
//! as `w[i / 2]` per row a gather again.
//!
//! Same bits as the slot passes: each row subtracts the same values in the same order — parent,
//! first child, second child — and where a row has fewer neighbours the slot pass subtracts the
//! +0 kept past the end of w, which here is the +0 padding w carries up to 2n + 1 (a child index
//! is at most 2n).

/// Whether width-3 `slots` (`slots[s * n + i]` row i's s-th neighbour, n where it has none) are
/// the heap tree's, in its order.
pub(super) fn is_heap(slots: &[u32], n: usize) -> bool {
    let (Ok(none), true) = (u32::try_from(n), slots.len() == 3 * n && n >= 3) else { return false };
    let at = |j: usize| u32::try_from(j).ok().filter(|&j| j < none).unwrap_or(none);
    (0..n).all(|i| {
        let expected = if i == 0 { [1, 2, none] } else { [at((i - 1) / 2), at(2 * i + 1), at(2 * i + 2)] };
        (0..3).all(|s| slots[s * n + i] == expected[s])
    })
}

/// The length of w for a heap of `n` rows: its values, then +0 up to the last child index, 2n.
pub(super) fn padded_len(n: usize) -> usize {
    2 * n + 1
}

/// acc_i = c·b_i − (((diag_i·w_i − w_parent) − w_child₁) − w_child₂) for every row, as the slot
/// passes compute it (row 0: − w₁ − w₂ − w_n, the last its slot's +0); `w` holds the n values
/// then +0 up to [`padded_len`].
#[inline(always)]
pub(super) fn laplacian(c: f64, w: &[f64], diag: &[f64], b: &[f64], acc: &mut [f64]) {
    let n = acc.len();
    if n == 0 {
        return;
    }
    let (w, diag, b) = (&w[..padded_len(n)], &diag[..n], &b[..n]);
    acc[0] = c * b[0] - (((diag[0] * w[0] - w[1]) - w[2]) - w[n]);
    // diag_i·w_i − w_parent into acc, rows 2q + 1 and 2q + 2 from their parent q.
    let pairs = (n - 1) / 2;
    let m = 2 * pairs;
    let (rows, d, x, p) = (&mut acc[1..1 + m], &diag[1..1 + m], &w[1..1 + m], &w[..pairs]);
    for q in 0..pairs {
        rows[2 * q] = d[2 * q] * x[2 * q] - p[q];
        rows[2 * q + 1] = d[2 * q + 1] * x[2 * q + 1] - p[q];
    }
    if m < n - 1 {
        // n even: the last row, n − 1, whose parent is `pairs`.
        acc[n - 1] = diag[n - 1] * w[n - 1] - w[pairs];
    }
    // Then the children and the leader link.
    for ((a, bi), ch) in acc[1..].iter_mut().zip(&b[1..]).zip(w[3..].chunks_exact(2)) {
        *a = c * bi - ((*a - ch[0]) - ch[1]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::Topology;

    /// Slots as `Slots::new` lays them out, from the topology's lists.
    fn slots(t: &Topology) -> Vec<u32> {
        let n = t.followers();
        let (offsets, index) = t.follower_adjacency();
        let mut s = vec![n as u32; 3 * n];
        for i in 0..n {
            for (k, &j) in index[offsets[i]..offsets[i + 1]].iter().enumerate() {
                s[k * n + i] = j as u32;
            }
        }
        s
    }

    #[test]
    fn the_preset_tree_is_a_heap_and_other_graphs_are_not() {
        for n in [3, 4, 5, 64, 65, 1000, 1001] {
            assert!(is_heap(&slots(&Topology::tree(n).unwrap()), n), "tree of {n}");
        }
        // A ring has width 2; the same tree's edges listed in another order list the neighbours
        // in another order; a tree with one edge moved is another graph.
        let n = 9;
        let mut edges: Vec<(usize, usize)> = Topology::tree(n).unwrap().edges().to_vec();
        edges.reverse();
        assert!(!is_heap(&slots(&Topology::custom(n, &edges).unwrap()), n));
        edges.reverse();
        edges[8] = (5, 9);
        let moved = Topology::custom(n, &edges).unwrap();
        assert!(!is_heap(&slots(&moved), n));
    }

    #[test]
    fn the_heap_laplacian_is_the_slot_rows_bit_for_bit() {
        for n in [1, 2, 3, 4, 7, 8, 100, 101] {
            let t = Topology::tree(n).unwrap();
            let s = slots(&t);
            let b = t.leader_links();
            let (offsets, _) = t.follower_adjacency();
            let diag: Vec<f64> = (0..n).map(|i| (offsets[i + 1] - offsets[i]) as f64 + b[i]).collect();
            let mut w: Vec<f64> =
                (0..n).map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3125 + 1e-3 * i as f64).collect();
            w.resize(padded_len(n), 0.0);
            let c = 0.7;
            let mut acc = vec![f64::NAN; n];
            laplacian(c, &w, &diag, &b, &mut acc);
            for i in 0..n {
                let mut lw = diag[i] * w[i];
                for k in 0..3 {
                    lw -= w[s[k * n + i] as usize];
                }
                let expected = c * b[i] - lw;
                assert_eq!(acc[i].to_bits(), expected.to_bits(), "tree of {n}, row {i}");
            }
        }
    }
}
