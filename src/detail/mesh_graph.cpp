#include "mesh_graph.h"

#include <algorithm>
#include <utility>

namespace hyperskin::detail {

Graph mesh_graph(int n, const Eigen::MatrixXi& faces) {
  std::vector<std::pair<int, int>> edges;
  edges.reserve(6 * faces.rows());
  for (int f = 0; f < faces.rows(); ++f)
    for (int c = 0; c < faces.cols(); ++c) {
      const int a = faces(f, c), b = faces(f, (c + 1) % faces.cols());
      if (a == b || a < 0 || b < 0 || a >= n || b >= n) continue;
      edges.emplace_back(a, b);
      edges.emplace_back(b, a);
    }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  Graph g;
  g.offsets.assign(n + 1, 0);
  for (const auto& e : edges) ++g.offsets[e.first + 1];
  for (int i = 0; i < n; ++i) g.offsets[i + 1] += g.offsets[i];
  g.neighbors.resize(edges.size());
  for (size_t k = 0; k < edges.size(); ++k) g.neighbors[k] = edges[k].second;  // edges are sorted by source
  return g;
}

std::vector<int> connected_components(const Graph& g, int n, int& count) {
  std::vector<int> component(n, -1), stack;
  count = 0;
  for (int seed = 0; seed < n; ++seed) {
    if (component[seed] >= 0) continue;
    component[seed] = count;
    stack.assign(1, seed);
    while (!stack.empty()) {
      const int i = stack.back();
      stack.pop_back();
      for (int k = g.offsets[i]; k < g.offsets[i + 1]; ++k)
        if (component[g.neighbors[k]] < 0) component[g.neighbors[k]] = count, stack.push_back(g.neighbors[k]);
    }
    ++count;
  }
  return component;
}

int mesh_pieces(int n, const Eigen::MatrixXi& faces, std::vector<int>& component) {
  component.clear();
  if (faces.rows() == 0) return 0;
  const Graph graph = mesh_graph(n, faces);
  for (int i = 0; i < n; ++i)
    if (graph.degree(i) == 0) return 0;
  int count = 0;
  component = connected_components(graph, n, count);
  return count;
}

std::vector<std::vector<int>> colour_classes(const Graph& g, int n) {
  std::vector<int> colour(n, -1);
  std::vector<std::vector<int>> classes;
  std::vector<char> used;
  for (int i = 0; i < n; ++i) {
    used.assign(classes.size() + 1, 0);
    for (int k = g.offsets[i]; k < g.offsets[i + 1]; ++k)
      if (colour[g.neighbors[k]] >= 0) used[colour[g.neighbors[k]]] = 1;
    int c = 0;
    while (used[c]) ++c;
    colour[i] = c;
    if (c == static_cast<int>(classes.size())) classes.emplace_back();
    classes[c].push_back(i);
  }
  return classes;
}

}  // namespace hyperskin::detail
