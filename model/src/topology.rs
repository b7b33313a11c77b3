//! Formation topologies: which agents are joined by virtual impedance links (SPEC §3), with the
//! grounded Laplacian and leader-link vector that the networked impedance dynamics use.
//!
//! Node 0 is the leader; followers are nodes 1..=n. Laplacian rows and columns are indexed by
//! follower (0-based, leader excluded), the same indexing as every per-follower slice in the crate.
//!
//! ## References
//! - SPEC §3 "Topologies" (Resolved): a link is a spring K and damper D between two displacements.
//! - Tsykunov et al., "SwarmTouch", 2019 (the star is their single-link model).

use nalgebra::DMatrix;

/// Which preset a topology came from (for reports; the edges are what matters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TopologyKind {
    /// Every follower linked to the leader only (grounded Laplacian = identity).
    Star,
    /// leader–f1–f2–…–fn–leader.
    Ring,
    /// A binary tree rooted at f1, which is the only follower linked to the leader.
    Tree,
    /// A user-supplied edge list.
    Custom,
}

/// Invalid topology input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    /// A topology needs at least one follower.
    #[error("a topology needs at least one follower")]
    NoFollowers,
    /// An edge names a node that does not exist.
    #[error("edge {edge} names node {node}, but there are only {agents} agents (leader = 0)")]
    IndexOutOfRange { edge: usize, node: usize, agents: usize },
    /// An edge joins a node to itself.
    #[error("edge {edge} links node {node} to itself")]
    SelfLink { edge: usize, node: usize },
    /// The same undirected link appears twice.
    #[error("edge {edge} duplicates the link {a}–{b}")]
    DuplicateEdge { edge: usize, a: usize, b: usize },
    /// Some follower has no path to the leader: its displacement would be undetermined.
    #[error("follower node {node} has no path to the leader")]
    Disconnected { node: usize },
    /// The eigendecomposition of L_g did not converge (not seen for a valid topology: L_g is
    /// symmetric with small integer entries; reported rather than assumed away).
    #[error("the eigendecomposition of the {followers}-follower grounded Laplacian did not converge")]
    NoSpectrum { followers: usize },
}

/// An undirected graph over the agents; validated on construction.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Topology {
    followers: usize,
    kind: TopologyKind,
    /// Undirected edges (a, b) with a < b, in node numbering (leader = 0).
    edges: Vec<(usize, usize)>,
}

impl Topology {
    /// Every follower linked to the leader.
    pub fn star(followers: usize) -> Result<Self, TopologyError> {
        let edges = (1..=followers).map(|i| (0, i)).collect();
        Self::build(followers, TopologyKind::Star, edges)
    }

    /// The ring leader–f1–…–fn–leader. For one follower the two leader links coincide, so the
    /// ring degenerates to the single link leader–f1 (the star).
    pub fn ring(followers: usize) -> Result<Self, TopologyError> {
        let mut edges: Vec<(usize, usize)> = (0..followers).map(|i| (i, i + 1)).collect();
        if followers >= 2 {
            edges.push((0, followers));
        }
        Self::build(followers, TopologyKind::Ring, edges)
    }

    /// A binary tree hanging from f1: leader–f1, and follower k (k ≥ 2) linked to follower ⌊k/2⌋
    /// (heap numbering). For three followers this is the paper's tree: leader–f1, f1–f2, f1–f3.
    /// The heap layout keeps the depth at ⌈log₂(n+1)⌉, so the slowest mode does not collapse the way
    /// a chain's would.
    pub fn tree(followers: usize) -> Result<Self, TopologyError> {
        let mut edges = Vec::with_capacity(followers);
        if followers >= 1 {
            edges.push((0, 1));
        }
        edges.extend((2..=followers).map(|k| (k / 2, k)));
        Self::build(followers, TopologyKind::Tree, edges)
    }

    /// A custom graph from undirected edges in node numbering (leader = 0, followers 1..=n).
    pub fn custom(followers: usize, edges: &[(usize, usize)]) -> Result<Self, TopologyError> {
        Self::build(followers, TopologyKind::Custom, edges.to_vec())
    }

    /// Number of followers (the leader is not counted).
    pub fn followers(&self) -> usize {
        self.followers
    }

    /// The preset this topology came from.
    pub fn kind(&self) -> TopologyKind {
        self.kind
    }

    /// Undirected edges (a, b), a < b, leader = node 0.
    pub fn edges(&self) -> &[(usize, usize)] {
        &self.edges
    }

    /// The grounded Laplacian L_g (n × n over followers): follower-to-follower links as in a graph
    /// Laplacian, and each link to the leader adds 1 on the diagonal.
    pub fn grounded_laplacian(&self) -> DMatrix<f64> {
        let n = self.followers;
        let mut l = DMatrix::zeros(n, n);
        for &(a, b) in &self.edges {
            if a == 0 {
                l[(b - 1, b - 1)] += 1.0;
            } else {
                let (i, j) = (a - 1, b - 1);
                l[(i, i)] += 1.0;
                l[(j, j)] += 1.0;
                l[(i, j)] -= 1.0;
                l[(j, i)] -= 1.0;
            }
        }
        l
    }

    /// b_i = 1 when follower i (0-based) links to the leader, else 0.
    pub fn leader_links(&self) -> Vec<f64> {
        let mut b = vec![0.0; self.followers];
        for &(a, c) in &self.edges {
            if a == 0 {
                b[c - 1] = 1.0;
            }
        }
        b
    }

    /// Eigenvalues of L_g in nondecreasing order (all positive for a valid topology).
    pub fn eigenvalues(&self) -> Result<Vec<f64>, TopologyError> {
        Ok(self.eigen()?.0)
    }

    /// Eigenvalues (nondecreasing) and orthonormal eigenvectors (columns) of L_g.
    ///
    /// faer decomposes (the workspace's library for dynamic-size linear algebra: its self-adjoint
    /// solver returns sorted eigenvalues and scales past the modal path's sizes); the vectors are
    /// handed over as the nalgebra matrix the modal simulator multiplies with its fixed-size states.
    pub fn eigen(&self) -> Result<(Vec<f64>, DMatrix<f64>), TopologyError> {
        let n = self.followers;
        let l = self.grounded_laplacian();
        let fl = faer::Mat::<f64>::from_fn(n, n, |i, j| l[(i, j)]);
        let evd = fl
            .self_adjoint_eigen(faer::Side::Lower)
            .map_err(|_| TopologyError::NoSpectrum { followers: n })?;
        let s = evd.S().column_vector();
        let u = evd.U();
        let vals = (0..n).map(|i| s[i]).collect();
        let vecs = DMatrix::from_fn(n, n, |i, j| u[(i, j)]);
        Ok((vals, vecs))
    }

    /// Follower-to-follower neighbour lists in compressed form (0-based followers): the neighbours
    /// of follower i are `index[offsets[i]..offsets[i + 1]]`. Used by the sparse simulator path.
    pub fn follower_adjacency(&self) -> (Vec<usize>, Vec<usize>) {
        let links = self.edges.iter().filter(|&&(a, _)| a != 0).map(|&(a, b)| (a - 1, b - 1));
        compressed_adjacency(self.followers, links)
    }

    fn build(followers: usize, kind: TopologyKind, raw: Vec<(usize, usize)>) -> Result<Self, TopologyError> {
        if followers == 0 {
            return Err(TopologyError::NoFollowers);
        }
        let agents = followers + 1;
        let mut edges = Vec::with_capacity(raw.len());
        // A set for the duplicate check and adjacency lists for the search keep the validation
        // O(edges) (a scan of the edges so far per edge, and of all edges per node, took about a
        // tenth of a second for a 10 000-follower ring).
        let mut seen = std::collections::HashSet::with_capacity(raw.len());
        for (e, &(a, b)) in raw.iter().enumerate() {
            for node in [a, b] {
                if node >= agents {
                    return Err(TopologyError::IndexOutOfRange { edge: e, node, agents });
                }
            }
            if a == b {
                return Err(TopologyError::SelfLink { edge: e, node: a });
            }
            let key = (a.min(b), a.max(b));
            if !seen.insert(key) {
                return Err(TopologyError::DuplicateEdge { edge: e, a: key.0, b: key.1 });
            }
            edges.push(key);
        }
        // Depth-first search from the leader over the undirected edges, on adjacency lists.
        let (start, neighbours) = compressed_adjacency(agents, edges.iter().copied());
        let mut reached = vec![false; agents];
        reached[0] = true;
        let mut stack = vec![0usize];
        while let Some(u) = stack.pop() {
            for &other in &neighbours[start[u]..start[u + 1]] {
                if !reached[other] {
                    reached[other] = true;
                    stack.push(other);
                }
            }
        }
        if let Some(node) = reached.iter().position(|r| !r) {
            return Err(TopologyError::Disconnected { node });
        }
        Ok(Self { followers, kind, edges })
    }
}

/// Neighbour lists of `nodes` nodes in compressed form from undirected `links`: the neighbours of
/// node i are `index[offsets[i]..offsets[i + 1]]`, in link order.
fn compressed_adjacency(
    nodes: usize,
    links: impl Iterator<Item = (usize, usize)> + Clone,
) -> (Vec<usize>, Vec<usize>) {
    let mut offsets = vec![0usize; nodes + 1];
    for (a, b) in links.clone() {
        offsets[a + 1] += 1;
        offsets[b + 1] += 1;
    }
    for i in 0..nodes {
        offsets[i + 1] += offsets[i];
    }
    let mut fill = offsets[..nodes].to_vec();
    let mut index = vec![0usize; offsets[nodes]];
    for (a, b) in links {
        index[fill[a]] = b;
        fill[a] += 1;
        index[fill[b]] = a;
        fill[b] += 1;
    }
    (offsets, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn star_laplacian_is_identity() {
        let t = Topology::star(3).unwrap();
        assert_eq!(t.grounded_laplacian(), DMatrix::identity(3, 3));
        assert_eq!(t.leader_links(), vec![1.0, 1.0, 1.0]);
        close(&t.eigenvalues().unwrap(), &[1.0, 1.0, 1.0], 1e-12);
    }

    #[test]
    fn ring_eigenvalues_match_spec() {
        let t = Topology::ring(3).unwrap();
        close(&t.eigenvalues().unwrap(), &[0.586, 2.0, 3.414], 1e-3);
        assert_eq!(t.leader_links(), vec![1.0, 0.0, 1.0]);
    }

    #[test]
    fn tree_eigenvalues_match_spec() {
        let t = Topology::tree(3).unwrap();
        assert_eq!(t.edges(), &[(0, 1), (1, 2), (1, 3)]);
        close(&t.eigenvalues().unwrap(), &[0.268, 1.0, 3.732], 1e-3);
        assert_eq!(t.leader_links(), vec![1.0, 0.0, 0.0]);
    }

    #[test]
    fn tree_generalises_as_binary_heap() {
        let t = Topology::tree(6).unwrap();
        assert_eq!(t.edges(), &[(0, 1), (1, 2), (1, 3), (2, 4), (2, 5), (3, 6)]);
        assert!(t.eigenvalues().unwrap().iter().all(|&l| l > 0.0));
    }

    #[test]
    fn ring_of_one_is_a_single_link() {
        let t = Topology::ring(1).unwrap();
        assert_eq!(t.edges(), &[(0, 1)]);
    }

    #[test]
    fn eigenvectors_diagonalise_laplacian() {
        let t = Topology::custom(4, &[(0, 2), (1, 2), (2, 3), (3, 4), (1, 4)]).unwrap();
        let (vals, u) = t.eigen().unwrap();
        let l = t.grounded_laplacian();
        let d = u.transpose() * &l * &u;
        for i in 0..4 {
            for j in 0..4 {
                let want = if i == j { vals[i] } else { 0.0 };
                assert!((d[(i, j)] - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn adjacency_lists_follower_links() {
        let t = Topology::ring(4).unwrap();
        let (off, idx) = t.follower_adjacency();
        assert_eq!(off, vec![0, 1, 3, 5, 6]);
        assert_eq!(&idx[off[1]..off[2]], &[0, 2]);
    }

    #[test]
    fn invalid_topologies_are_rejected() {
        assert_eq!(Topology::star(0), Err(TopologyError::NoFollowers));
        assert_eq!(
            Topology::custom(2, &[(0, 1), (1, 3)]),
            Err(TopologyError::IndexOutOfRange { edge: 1, node: 3, agents: 3 })
        );
        assert_eq!(Topology::custom(2, &[(0, 1), (2, 2)]), Err(TopologyError::SelfLink { edge: 1, node: 2 }));
        assert_eq!(
            Topology::custom(2, &[(0, 1), (1, 2), (2, 1)]),
            Err(TopologyError::DuplicateEdge { edge: 2, a: 1, b: 2 })
        );
        assert_eq!(Topology::custom(3, &[(0, 1), (2, 3)]), Err(TopologyError::Disconnected { node: 2 }));
    }

    #[test]
    fn connectivity_follows_links_in_both_directions() {
        // Followers 1 and 2 are reached only from follower 3, the higher end of their links.
        assert!(Topology::custom(3, &[(0, 3), (1, 3), (3, 2)]).is_ok());
        assert_eq!(
            Topology::custom(4, &[(0, 3), (1, 3), (2, 4)]),
            Err(TopologyError::Disconnected { node: 2 })
        );
        // A ring of 10 000 given in reverse order validates; a repeated link is found.
        let n = 10_000;
        let mut ring: Vec<(usize, usize)> = (0..n).map(|i| (i, i + 1)).chain([(n, 0)]).collect();
        ring.reverse();
        assert!(Topology::custom(n, &ring).is_ok());
        ring.push((n / 2, n / 2 + 1));
        assert_eq!(
            Topology::custom(n, &ring),
            Err(TopologyError::DuplicateEdge { edge: n + 1, a: n / 2, b: n / 2 + 1 })
        );
    }
}
