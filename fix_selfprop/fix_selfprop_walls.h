/* -*- c++ -*- ----------------------------------------------------------
   fix selfprop/walls: immovable flat walls with the Hooke law and linear
   dashpots of the study's contacts, both axes in one pass over the atoms.
------------------------------------------------------------------------- */

#ifndef LMP_FIX_SELFPROP_WALLS_H
#define LMP_FIX_SELFPROP_WALLS_H

#include "fix.h"

#include <vector>

namespace LAMMPS_NS {

class FixSelfPropWalls : public Fix {
 public:
  FixSelfPropWalls(class LAMMPS *, int, char **);

  int setmask() override;
  void init() override;
  void setup(int) override;
  void min_setup(int) override {}
  void post_force(int) override;
  double memory_usage() override;

 private:
  double kn, gamman, gammat, xmu;
  int axis_flag[2];    // walls normal to x and/or y
  double lo[2], hi[2];

  // the local atoms that may reach a wall before the next neighbour-list build
  std::vector<int> near;
  bigint near_built;    // the build (neighbor->lastcall) they were chosen at, or STALE
  int near_nlocal;

  void choose_near();
};

}    // namespace LAMMPS_NS

#endif
