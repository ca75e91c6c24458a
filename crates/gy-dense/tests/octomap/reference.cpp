// OctoMap 1.9 as the reference for gy-dense's octree (tests/octomap_reference.rs).
//   reference build SCANS.txt OUT.bt   insert the scans with insertPointCloud, write .bt
//   reference read IN.bt               read a .bt, print "size N leaves L occupied O"
//   reference bench SCANS.txt RUNS     build the tree RUNS times from the scans read once,
//                                      print "build_ms MEDIAN size N" (bench/dense_vs_pcl_octomap.py)
// SCANS.txt: "res R" then, per scan, "scan ox oy oz maxrange n" and n lines "x y z".
#include <octomap/octomap.h>
#include <algorithm>
#include <chrono>
#include <fstream>
#include <vector>
#include <iostream>
#include <string>

int main(int argc, char** argv) {
  if (argc < 3) return 2;
  std::string mode = argv[1];
  if (mode == "read") {
    octomap::OcTree tree(0.1);
    if (!tree.readBinary(std::string(argv[2]))) return 1;
    size_t leaves = 0, occupied = 0;
    for (auto it = tree.begin_leafs(); it != tree.end_leafs(); ++it) {
      ++leaves;
      if (tree.isNodeOccupied(*it)) ++occupied;
    }
    std::cout << "size " << tree.size() << " leaves " << leaves << " occupied " << occupied << std::endl;
    return 0;
  }
  if ((mode != "build" && mode != "bench") || argc < 4) return 2;
  std::ifstream in(argv[2]);
  std::string word;
  double res;
  in >> word >> res;
  struct Scan {
    octomap::Pointcloud cloud;
    octomap::point3d origin;
    double maxrange;
  };
  std::vector<Scan> scans;
  while (in >> word) {
    float ox, oy, oz;
    double maxrange;
    size_t n;
    in >> ox >> oy >> oz >> maxrange >> n;
    Scan scan{octomap::Pointcloud(), octomap::point3d(ox, oy, oz), maxrange};
    for (size_t i = 0; i < n; ++i) {
      float x, y, z;
      in >> x >> y >> z;
      scan.cloud.push_back(x, y, z);
    }
    scans.push_back(scan);
  }
  if (mode == "build") {
    octomap::OcTree tree(res);
    for (const Scan& s : scans) tree.insertPointCloud(s.cloud, s.origin, s.maxrange);
    return tree.writeBinary(std::string(argv[3])) ? 0 : 1;
  }
  int runs = std::stoi(argv[3]);
  std::vector<double> ms;
  size_t size = 0;
  for (int r = 0; r < runs; ++r) {
    auto start = std::chrono::steady_clock::now();
    octomap::OcTree tree(res);
    for (const Scan& s : scans) tree.insertPointCloud(s.cloud, s.origin, s.maxrange);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    size = tree.size();
  }
  std::sort(ms.begin(), ms.end());
  std::cout << "build_ms " << ms[ms.size() / 2] << " size " << size << std::endl;
  return 0;
}
