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
  ~FixSelfProp() override;

  int setmask() override;
  void init() override;
  void setup(int) override;
  void init_list(int, class NeighList *) override;
  void min_setup(int) override {}
  void post_force(int) override;
  void end_of_step() override;
  double compute_scalar() override;
  double compute_vector(int) override;
  double memory_usage() override;

  // the per-atom noise angle and the held density factor travel with their atom and are
  // kept in restart files
  void grow_arrays(int) override;
  void copy_arrays(int, int, int) override;
  void set_arrays(int) override;
  int pack_exchange(int, double *) override;
  int unpack_exchange(int, double *) override;
  int pack_restart(int, double *) override;
  void unpack_restart(int, int) override;
  int size_restart(int) override { return 1 + nperatom; }
  int maxsize_restart() override { return 1 + nperatom; }

 private:
  double accel;    // acceleration modulus a (force / mass)
  double vmin;     // below this speed the direction of v is undefined
  int rest_mode;   // what a disk with |v| <= vmin gets: REST_NONE or REST_RANDOM
  uint64_t seed;
  double rot_diff;        // rotational diffusion coefficient D_r of the noise angle (0: no noise)
  uint64_t noise_seed;
  double *theta;          // per-atom angle of the force from the velocity direction
  double c_star;          // density drive: modulus a * max(0, 1 - C_local / c_star); 0: off
  double rc;              // radius of the disk C_local is measured in
  int density_every;      // f(C_i) recomputed on steps that are multiples of this, held between
  int occasional;         // the density list is built when the factors are updated (build_one)
  double *fheld;          // per-atom f(C_i) of the last update (density_every > 1); < 0: not yet computed
  bool fheld_unset;       // some disk may lack a held factor (new, or read back): look off the schedule
  int nperatom;           // per-atom values that travel with an atom: theta and/or fheld
  double *area;           // density_every > 1: sum of r_j^2 within rc of each owned disk, the update's scratch
  int maxarea;
  class NeighList *list;

  // local tallies of the last post_force, reduced over ranks only when asked
  double local_tally[3];
  double global_tally[3];
  bigint reduced_step;

  double random_angle(tagint tag, bigint step) const;
  double packing_factor(int i) const;
  double factor_of_area(double area) const;
  void accumulate_areas();
  void update_held_factors();
  void reduce_tallies();
};

}    // namespace LAMMPS_NS

#endif
