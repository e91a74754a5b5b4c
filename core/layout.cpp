#include "layout.hpp"

namespace cobot {

const ObstacleRow& obstacle_row() {
  static const ObstacleRow row;
  return row;
}

const PartRow& part_row() {
  static const PartRow row;
  return row;
}

const PairRow& pair_row() {
  static const PairRow row;
  return row;
}

}  // namespace cobot
