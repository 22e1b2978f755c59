#pragma once
/// @file mesh_graph.h
/// The mesh's vertex graph, for the refinement's smoothness term: adjacency from the faces, and a greedy colouring so
/// that the vertices of one colour can be updated in parallel, each seeing its neighbours' latest weights. And its
/// connected components, the mesh's pieces, for Step 2's start from them (closest_flat.cpp) and the fit's warning
/// about them (animation_checks.cpp).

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

/// The connected components: component[i] in [0, count) for each of the n vertices, numbered in the order of their
/// lowest vertex (a vertex in no face is a component of its own).
std::vector<int> connected_components(const Graph& g, int n, int& count);

/// The mesh's pieces where each can take handles of its own (Step 2's start from them): the connected components'
/// count, with `component` as connected_components, where there are faces and every vertex is in one; else 0 (a stray
/// vertex would be a piece of its own, and take a handle).
int mesh_pieces(int n, const Eigen::MatrixXi& faces, std::vector<int>& component);

/// Greedy colouring: no two neighbours share a colour. Returns the vertices of each colour, in increasing order.
std::vector<std::vector<int>> colour_classes(const Graph& g, int n);

}  // namespace hyperskin::detail
