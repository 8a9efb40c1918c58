/* -*- c++ -*- ----------------------------------------------------------
   fix selfprop: a force of constant modulus m*a along each disk's own
   velocity (Limon Duparcmeur, Herrmann & Troadec, J. Phys. I 5, 1119, 1995).
------------------------------------------------------------------------- */

#ifndef LMP_FIX_SELFPROP_H
#define LMP_FIX_SELFPROP_H

#include "fix.h"

#include <cstdint>

namespace LAMMPS_NS {

class FixSelfProp : public Fix {
 public:
  FixSelfProp(class LAMMPS *, int, char **);

  int setmask() override;
  void init() override;
  void setup(int) override;
  void min_setup(int) override {}
  void post_force(int) override;
  double compute_scalar() override;
  double compute_vector(int) override;
  double memory_usage() override { return 0.0; }

 private:
  double accel;    // acceleration modulus a (force / mass)
  double vmin;     // below this speed the direction of v is undefined
  int rest_mode;   // what a disk with |v| <= vmin gets: REST_NONE or REST_RANDOM
  uint64_t seed;

  // local tallies of the last post_force, reduced over ranks only when asked
  double local_tally[2];
  double global_tally[2];
  bigint reduced_step;

  double random_angle(tagint tag, bigint step) const;
  void reduce_tallies();
};

}    // namespace LAMMPS_NS

#endif
