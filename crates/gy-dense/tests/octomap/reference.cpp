// OctoMap 1.9 as the reference for gy-dense's octree (tests/octomap_reference.rs).
//   reference build SCANS.txt OUT.bt   insert the scans with insertPointCloud, write .bt
//   reference read IN.bt               read a .bt, print "size N leaves L occupied O"
// SCANS.txt: "res R" then, per scan, "scan ox oy oz maxrange n" and n lines "x y z".
#include <octomap/octomap.h>
#include <fstream>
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
  if (mode != "build" || argc < 4) return 2;
  std::ifstream in(argv[2]);
  std::string word;
  double res;
  in >> word >> res;
  octomap::OcTree tree(res);
  while (in >> word) {
    float ox, oy, oz;
    double maxrange;
    size_t n;
    in >> ox >> oy >> oz >> maxrange >> n;
    octomap::Pointcloud cloud;
    for (size_t i = 0; i < n; ++i) {
      float x, y, z;
      in >> x >> y >> z;
      cloud.push_back(x, y, z);
    }
    tree.insertPointCloud(cloud, octomap::point3d(ox, oy, oz), maxrange);
  }
  return tree.writeBinary(std::string(argv[3])) ? 0 : 1;
}
