#pragma once
/// @file mesh_graph.h
/// The mesh's vertex graph, for the refinement's smoothness term: adjacency from the faces, and a greedy colouring so
/// that the vertices of one colour can be updated in parallel, each seeing its neighbours' latest weights.

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Undirected vertex adjacency in compressed rows: the neighbours of i are neighbors[offsets[i] .. offsets[i+1]).
struct Graph {
  std::vector<int> offsets, neighbors;
  int degree(int i) const { return offsets[i + 1] - offsets[i]; }
};

/// The adjacency of n vertices from F by 3 faces (indices outside [0, n) and degenerate edges are skipped).
Graph mesh_graph(int n, const Eigen::MatrixXi& faces);

/// Greedy colouring: no two neighbours share a colour. Returns the vertices of each colour, in increasing order.
std::vector<std::vector<int>> colour_classes(const Graph& g, int n);

}  // namespace hyperskin::detail
