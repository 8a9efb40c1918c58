/* ----------------------------------------------------------------------
   fix ID group selfprop a [vmin V] [rest none | rest random SEED]

   F_i = m_i * a * v_i / |v_i| on every atom of the group.

   The acceleration modulus a is mass independent, so the force uses the
   per-atom mass (rmass) when the atom style has one, else the per-type mass.
   A disk with |v_i| <= vmin (default 1e-7) has no direction: with rest none
   (default) it gets no force; with rest random SEED it gets m_i * a along an
   in-plane angle hashed from (SEED, atom id, step), the same on any number of
   ranks. Either way it is counted in the global vector's [1].
   Global scalar: injected power sum_i F_i . v_i (extensive), with the velocities
   the force was computed from (the half-step ones inside a Verlet run).
   Global vector: [0] the same power, [1] number of atoms with |v| <= vmin.
------------------------------------------------------------------------- */

#include "fix_selfprop.h"

#include "atom.h"
#include "domain.h"
#include "error.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;

namespace {
enum { REST_NONE = 0, REST_RANDOM = 1 };

// splitmix64: a stateless hash, so that the "random" rest direction of a disk
// depends only on (seed, atom id, step) and not on how atoms are spread over ranks
inline uint64_t splitmix64(uint64_t x)
{
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}
}    // namespace

FixSelfProp::FixSelfProp(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), accel(0.0), vmin(1.0e-7), rest_mode(REST_NONE), seed(0), reduced_step(-1)
{
  if (narg < 4) utils::missing_cmd_args(FLERR, "fix selfprop", error);

  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 2;
  global_freq = 1;
  extscalar = 1;
  extvector = 1;
  dynamic_group_allow = 1;

  accel = utils::numeric(FLERR, arg[3], false, lmp);
  if (accel < 0.0)
    error->all(FLERR, "Fix selfprop acceleration modulus a must be >= 0, got {}", arg[3]);

  int iarg = 4;
  while (iarg < narg) {
    if (strcmp(arg[iarg], "vmin") == 0) {
      if (iarg + 2 > narg) utils::missing_cmd_args(FLERR, "fix selfprop vmin", error);
      vmin = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (vmin < 0.0) error->all(FLERR, "Fix selfprop vmin must be >= 0, got {}", arg[iarg + 1]);
      iarg += 2;
    } else if (strcmp(arg[iarg], "rest") == 0) {
      if (iarg + 2 > narg) utils::missing_cmd_args(FLERR, "fix selfprop rest", error);
      if (strcmp(arg[iarg + 1], "none") == 0) {
        rest_mode = REST_NONE;
        iarg += 2;
      } else if (strcmp(arg[iarg + 1], "random") == 0) {
        if (iarg + 3 > narg) utils::missing_cmd_args(FLERR, "fix selfprop rest random", error);
        rest_mode = REST_RANDOM;
        const int s = utils::inumeric(FLERR, arg[iarg + 2], false, lmp);
        if (s <= 0) error->all(FLERR, "Fix selfprop rest random seed must be > 0, got {}", s);
        seed = static_cast<uint64_t>(s);
        iarg += 3;
      } else {
        error->all(FLERR, "Unknown fix selfprop rest mode: {} (use none or random SEED)",
                   arg[iarg + 1]);
      }
    } else {
      error->all(FLERR, "Unknown fix selfprop keyword: {} (known: vmin, rest)", arg[iarg]);
    }
  }

  local_tally[0] = local_tally[1] = 0.0;
  global_tally[0] = global_tally[1] = 0.0;
}

int FixSelfProp::setmask()
{
  int mask = 0;
  mask |= POST_FORCE;
  return mask;
}

void FixSelfProp::init()
{
  // per-type masses are checked by LAMMPS itself ("Not all per-type masses are set")
  if (!atom->rmass_flag && atom->mass == nullptr)
    error->all(FLERR, "Fix selfprop needs per-atom or per-type masses");
}

void FixSelfProp::setup(int vflag)
{
  post_force(vflag);
}

double FixSelfProp::random_angle(tagint tag, bigint step) const
{
  uint64_t h = splitmix64(seed ^ splitmix64(static_cast<uint64_t>(tag) ^
                                            splitmix64(static_cast<uint64_t>(step))));
  // 53 random bits -> uniform in [0, 1)
  const double u = static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
  return 2.0 * M_PI * u;
}

void FixSelfProp::post_force(int /*vflag*/)
{
  double **v = atom->v;
  double **f = atom->f;
  const int *mask = atom->mask;
  const int *type = atom->type;
  const tagint *tag = atom->tag;
  const double *rmass = atom->rmass;
  const double *mass = atom->mass;
  const int nlocal = atom->nlocal;
  const double vmin2 = vmin * vmin;
  const int dim3 = (domain->dimension == 3);

  double power = 0.0;
  double nrest = 0.0;

  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double m = rmass ? rmass[i] : mass[type[i]];
    const double fmag = m * accel;
    const double v2 = v[i][0] * v[i][0] + v[i][1] * v[i][1] + v[i][2] * v[i][2];
    if (v2 <= vmin2) {
      nrest += 1.0;
      if (rest_mode == REST_RANDOM) {
        // in 2D push within the plane; in 3D the same in-plane choice keeps
        // the rule simple and documented
        const double phi = random_angle(tag[i], update->ntimestep);
        f[i][0] += fmag * cos(phi);
        f[i][1] += fmag * sin(phi);
        power += fmag * (cos(phi) * v[i][0] + sin(phi) * v[i][1]);
      }
      continue;
    }
    const double vnorm = sqrt(v2);
    const double s = fmag / vnorm;
    f[i][0] += s * v[i][0];
    f[i][1] += s * v[i][1];
    if (dim3) f[i][2] += s * v[i][2];
    power += fmag * vnorm;
  }
  local_tally[0] = power;
  local_tally[1] = nrest;
  reduced_step = -1;
}

void FixSelfProp::reduce_tallies()
{
  if (reduced_step == update->ntimestep) return;
  MPI_Allreduce(local_tally, global_tally, 2, MPI_DOUBLE, MPI_SUM, world);
  reduced_step = update->ntimestep;
}

double FixSelfProp::compute_scalar()
{
  reduce_tallies();
  return global_tally[0];
}

double FixSelfProp::compute_vector(int n)
{
  reduce_tallies();
  return global_tally[n];
}
