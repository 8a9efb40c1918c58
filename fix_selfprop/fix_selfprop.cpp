/* ----------------------------------------------------------------------
   fix ID group selfprop a [vmin V] [rest none | rest random SEED]
                           [noise D_R seed SEED] [density C_STAR rc RC [every K]]

   F_i = m_i * a * v_i / |v_i| on every atom of the group.

   With noise D_R > 0 (2D only) the force is m_i a along v_i / |v_i| turned by a
   per-atom angle theta_i that diffuses, d theta_i = sqrt(2 D_R) dW_i: at the end
   of each step theta_i += sqrt(2 D_R dt) xi, xi a standard normal number hashed
   from (SEED, atom id, step), so the noise does not depend on how atoms are
   spread over ranks. theta_i starts at 0, travels with its atom and is kept in
   restart files (define the fix again, same ID, after read_restart). Why this
   model: it perturbs only the direction of the study's drive, relative to the
   motion, and keeps its modulus, so noise D_R = 0 is today's fix, and at
   constant speed the force direction decorrelates as exp(-D_R t), the
   active-Brownian rule. Its consequence: theta_i is a free random walk, so
   after a time of order 1/D_R the force may point anywhere relative to v_i; a
   disk with |theta_i| > pi/2 is braked, and stalls near rest until theta_i
   turns back (with rest random it is then pushed in a random direction). The
   angle advances in
   end_of_step, not post_force, so the force a run's setup recomputes does not
   advance it: a run split into several (run N upto) repeats an unsplit one.

   With density C_STAR rc RC the modulus is m_i a f(C_i), f(C) = max(0, 1 - C/C_STAR),
   a drive that weakens where disks crowd and vanishes at C_STAR. C_i is the
   packing fraction of disk i's neighbours in the circle of radius RC about its
   centre, sum_{j != i, r_ij < RC} pi r_j^2 / (pi RC^2): a whole disk counts when
   its centre is inside (the rule stays local and cheap), and disk i itself
   does not, so an isolated disk feels m_i a. The neighbours come from a
   neighbour list of cutoff RC (full with K = 1, half with K > 1, below); RC + skin
   must lie within the ghost cutoff (comm_modify cutoff). Needs atom radii.
   With every K (default 1) f(C_i) is recomputed only on steps that are multiples
   of K and held per atom in between: C_i changes on the time a disk needs to
   move a fraction of its radius, hundreds of steps, while the pass over the
   neighbours costs several times the rest of the drive. The list is then an
   occasional one, built on the update steps only (and only when atoms were
   reneighboured since), not with every reneighbouring, and a half one with newton
   off: each owned-owned pair once, each owned-ghost pair on both ranks, so one pass
   over the pairs gives every owned disk its sum (i gets r_j^2, an owned j r_i^2, a
   ghost j its share on its own rank) and the list holds about half the pairs of a
   full one to build and to walk. The schedule is keyed on
   the step number, not on the steps since the run began, and the held factor
   travels with its atom and is kept in restart files like theta, so a run split
   into several (run N upto) or resumed from a restart repeats an unsplit one. A
   disk with no held factor yet (the first run starting off the schedule, a disk
   created later, a restart from a fix that kept no per-atom values) gets one at
   once, from a whole pass over the list (a half list has no row of all of a
   disk's neighbours); a restart whose per-atom values do not match this fix's options is
   refused. K = 1 recomputes every step from a perpetual list, with no per-atom
   state: the fix as it was before every.

   The acceleration modulus a is mass independent, so the force uses the
   per-atom mass (rmass) when the atom style has one, else the per-type mass.
   A disk with |v_i| <= vmin (default 1e-7) has no direction: with rest none
   (default) it gets no force; with rest random SEED it gets m_i * a along an
   in-plane angle hashed from (SEED, atom id, step), the same on any number of
   ranks. Either way it is counted in the global vector's [1].
   Global scalar: injected power sum_i F_i . v_i (extensive), with the velocities
   the force was computed from (the half-step ones inside a Verlet run).
   Global vector: [0] the same power, [1] number of atoms with |v| <= vmin,
   [2] sum of the modulus factors f_i over the group (1 each without density).
------------------------------------------------------------------------- */

#include "fix_selfprop.h"

#include "atom.h"
#include "comm.h"
#include "domain.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "pair.h"
#include "update.h"
#include "utils.h"

#include <cmath>
#include <cstring>

// the LAMMPS wheel this plugin builds against ships no neigh_request.h; inside a LAMMPS
// source tree the real header is used
#if __has_include("neigh_request.h")
#include "neigh_request.h"
#else
namespace LAMMPS_NS {
class NeighRequest {
 public:
  void set_cutoff(double);
};
}    // namespace LAMMPS_NS
#endif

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

// 53 random bits -> uniform in [0, 1)
inline double unit_uniform(uint64_t h)
{
  return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

// salts: the noise stream differs from the rest-direction stream for the same seed
constexpr uint64_t NOISE_SALT_A = 0x6A09E667F3BCC908ULL;
constexpr uint64_t NOISE_SALT_B = 0xBB67AE8584CAA73BULL;
}    // namespace

FixSelfProp::FixSelfProp(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), accel(0.0), vmin(1.0e-7), rest_mode(REST_NONE), seed(0), rot_diff(0.0),
    noise_seed(0), theta(nullptr), c_star(0.0), rc(0.0), density_every(1), occasional(0),
    fheld(nullptr), fheld_unset(true), nperatom(0), area(nullptr), maxarea(0), list(nullptr),
    reduced_step(-1)
{
  if (narg < 4) utils::missing_cmd_args(FLERR, "fix selfprop", error);

  scalar_flag = 1;
  vector_flag = 1;
  size_vector = 3;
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
    } else if (strcmp(arg[iarg], "noise") == 0) {
      if (iarg + 4 > narg) utils::missing_cmd_args(FLERR, "fix selfprop noise", error);
      rot_diff = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (rot_diff < 0.0) error->all(FLERR, "Fix selfprop noise D_r must be >= 0, got {}", arg[iarg + 1]);
      if (strcmp(arg[iarg + 2], "seed") != 0)
        error->all(FLERR, "Fix selfprop noise {} needs seed SEED next, got {}", arg[iarg + 1], arg[iarg + 2]);
      const int s = utils::inumeric(FLERR, arg[iarg + 3], false, lmp);
      if (s <= 0) error->all(FLERR, "Fix selfprop noise seed must be > 0, got {}", arg[iarg + 3]);
      noise_seed = static_cast<uint64_t>(s);
      iarg += 4;
    } else if (strcmp(arg[iarg], "density") == 0) {
      if (iarg + 4 > narg) utils::missing_cmd_args(FLERR, "fix selfprop density", error);
      c_star = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      if (c_star <= 0.0) error->all(FLERR, "Fix selfprop density C_star must be > 0, got {}", arg[iarg + 1]);
      if (strcmp(arg[iarg + 2], "rc") != 0)
        error->all(FLERR, "Fix selfprop density {} needs rc RC next, got {}", arg[iarg + 1], arg[iarg + 2]);
      rc = utils::numeric(FLERR, arg[iarg + 3], false, lmp);
      if (rc <= 0.0) error->all(FLERR, "Fix selfprop density rc must be > 0, got {}", arg[iarg + 3]);
      iarg += 4;
      if (iarg < narg && strcmp(arg[iarg], "every") == 0) {
        if (iarg + 2 > narg) utils::missing_cmd_args(FLERR, "fix selfprop density every", error);
        density_every = utils::inumeric(FLERR, arg[iarg + 1], false, lmp);
        if (density_every < 1)
          error->all(FLERR, "Fix selfprop density every K must be >= 1, got {}", arg[iarg + 1]);
        iarg += 2;
      }
    } else {
      error->all(FLERR, "Unknown fix selfprop keyword: {} (known: vmin, rest, noise, density)", arg[iarg]);
    }
  }
  if (c_star > 0.0 && !atom->radius_flag)
    error->all(FLERR, "Fix selfprop density requires atom attribute radius (atom_style sphere)");
  if (c_star <= 0.0) density_every = 1;
  // between the updates of the held factors the list is unused: building it with every
  // reneighbouring costs more than the updates themselves (docs/explorations.md section 5)
  occasional = density_every > 1;
  if (rot_diff > 0.0) {
    if (domain->dimension != 2) error->all(FLERR, "Fix selfprop noise needs a 2D simulation (dimension 2)");
    nperatom++;
  }
  if (density_every > 1) nperatom++;
  if (nperatom > 0) {
    restart_peratom = 1;
    create_attribute = 1;    // a disk created later gets set_arrays: theta 0, no held factor
    maxexchange = nperatom;
    FixSelfProp::grow_arrays(atom->nmax);
    atom->add_callback(Atom::GROW);
    atom->add_callback(Atom::RESTART);
    for (int i = 0; i < atom->nlocal; i++) FixSelfProp::set_arrays(i);
  }

  local_tally[0] = local_tally[1] = local_tally[2] = 0.0;
  global_tally[0] = global_tally[1] = global_tally[2] = 0.0;
}

FixSelfProp::~FixSelfProp()
{
  if (nperatom > 0) {
    atom->delete_callback(id, Atom::GROW);
    atom->delete_callback(id, Atom::RESTART);
  }
  memory->destroy(theta);
  memory->destroy(fheld);
  memory->destroy(area);
}

int FixSelfProp::setmask()
{
  int mask = 0;
  mask |= POST_FORCE;
  if (rot_diff > 0.0) mask |= END_OF_STEP;
  return mask;
}

void FixSelfProp::init()
{
  // per-type masses are checked by LAMMPS itself ("Not all per-type masses are set")
  if (!atom->rmass_flag && atom->mass == nullptr)
    error->all(FLERR, "Fix selfprop needs per-atom or per-type masses");
  if (c_star > 0.0) {
    if (force->pair == nullptr)
      error->all(FLERR, "Fix selfprop density needs a pair style (LAMMPS builds neighbour lists only with one)");
    // the neighbours of an owned disk near a rank's edge are ghosts: they must be there
    const double ghost = MAX(force->pair->cutforce + neighbor->skin, comm->cutghostuser);
    if (rc + neighbor->skin > ghost)
      error->all(FLERR, "Fix selfprop density rc {} + skin {} exceeds the ghost cutoff {}: use comm_modify cutoff {}",
                 rc, neighbor->skin, ghost, rc + neighbor->skin);
    // K = 1 keeps the full list and per-disk sums of the fix before every, to the bit; K > 1
    // takes a half list, about half the pairs to build and walk, all sums in one pass. A
    // perpetual list of custom cutoff holds pairs out to rc + skin, an occasional one only out
    // to its cutoff, and build_one reuses it until the atoms are reneighboured: its cutoff
    // takes the skin, so that a disk that moved inside rc since the build is counted
    neighbor->add_request(this, occasional ? NeighConst::REQ_OCCASIONAL | NeighConst::REQ_NEWTON_OFF
                                           : NeighConst::REQ_FULL)
        ->set_cutoff(occasional ? rc + neighbor->skin : rc);
  }
}

void FixSelfProp::init_list(int /*id*/, NeighList *ptr)
{
  list = ptr;
}

double FixSelfProp::packing_factor(int i) const
{
  double **x = atom->x;
  const double *radius = atom->radius;
  const int *jlist = list->firstneigh[i];
  const int jnum = list->numneigh[i];
  const double rc2 = rc * rc;
  // local copies: the compiler cannot keep x[i] in registers across the loads of x[j]
  const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
  double area = 0.0;    // sum of r_j^2 (pi cancels)
  for (int jj = 0; jj < jnum; jj++) {
    const int j = jlist[jj] & NEIGHMASK;
    const double *xj = x[j];
    const double dx = xi - xj[0], dy = yi - xj[1], dz = zi - xj[2];
    const double r = radius[j];
    area += (dx * dx + dy * dy + dz * dz < rc2) ? r * r : 0.0;
  }
  return factor_of_area(area);
}

double FixSelfProp::factor_of_area(double area) const
{
  // area: sum of r_j^2 within rc, so C_i = area / rc^2 (pi cancels)
  const double f = 1.0 - area / (rc * rc) / c_star;
  return f > 0.0 ? f : 0.0;
}

void FixSelfProp::accumulate_areas()
{
  double **x = atom->x;
  const double *radius = atom->radius;
  const int nlocal = atom->nlocal;
  const double rc2 = rc * rc;
  if (nlocal > maxarea) {
    maxarea = atom->nmax;
    memory->destroy(area);
    memory->create(area, maxarea, "selfprop:area");
  }
  for (int i = 0; i < nlocal; i++) area[i] = 0.0;
  const int inum = list->inum;
  const int *ilist = list->ilist;
  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int *jlist = list->firstneigh[i];
    const int jnum = list->numneigh[i];
    const double xi = x[i][0], yi = x[i][1], zi = x[i][2];
    const double ri2 = radius[i] * radius[i];
    double ai = 0.0;    // in a register: area[i] may alias the area[j] stores of the row
    for (int jj = 0; jj < jnum; jj++) {
      const int j = jlist[jj] & NEIGHMASK;
      const double *xj = x[j];
      const double dx = xi - xj[0], dy = yi - xj[1], dz = zi - xj[2];
      if (dx * dx + dy * dy + dz * dz >= rc2) continue;
      ai += radius[j] * radius[j];
      // a ghost's own rank (or, for a periodic image, its owned original) has the pair too
      if (j < nlocal) area[j] += ri2;
    }
    area[i] += ai;
  }
}

void FixSelfProp::update_held_factors()
{
  const int nlocal = atom->nlocal;
  // due: every disk; off the schedule only those without a factor yet, looked for only
  // after disks were created or read back (a pass over the disks every step costs a few
  // per cent of the plain drive)
  const bool due = update->ntimestep % density_every == 0;
  if (!due && !fheld_unset) return;
  fheld_unset = false;
  bool built = false;
  for (int i = 0; i < nlocal; i++) {
    // every disk, in the group or not: one that joins a dynamic group holds a factor already
    if (!due && fheld[i] >= 0.0) continue;
    if (!built) {
      // LAMMPS builds it only when atoms were reneighboured since its last build; a half
      // list gives no disk its sum alone, so even one disk without a factor costs a pass
      neighbor->build_one(list);
      accumulate_areas();
      built = true;
    }
    fheld[i] = factor_of_area(area[i]);
  }
}

void FixSelfProp::setup(int vflag)
{
  post_force(vflag);
}

double FixSelfProp::random_angle(tagint tag, bigint step) const
{
  uint64_t h = splitmix64(seed ^ splitmix64(static_cast<uint64_t>(tag) ^
                                            splitmix64(static_cast<uint64_t>(step))));
  return 2.0 * M_PI * unit_uniform(h);
}

void FixSelfProp::end_of_step()
{
  const int *mask = atom->mask;
  const tagint *tag = atom->tag;
  const int nlocal = atom->nlocal;
  const double sigma = sqrt(2.0 * rot_diff * update->dt);
  const uint64_t step = splitmix64(static_cast<uint64_t>(update->ntimestep));
  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const uint64_t h = splitmix64(noise_seed ^ splitmix64(static_cast<uint64_t>(tag[i]) ^ step));
    // Box-Muller from two independent hashes of the same key; 1 - u keeps log() finite
    const double u1 = 1.0 - unit_uniform(splitmix64(h ^ NOISE_SALT_A));
    const double u2 = unit_uniform(splitmix64(h ^ NOISE_SALT_B));
    theta[i] += sigma * sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
  }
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
  double fsum = 0.0;
  if (fheld) update_held_factors();

  for (int i = 0; i < nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double m = rmass ? rmass[i] : mass[type[i]];
    // firstneigh is indexed by the local atom, and a full list has a row for every owned one
    const double fi = fheld ? fheld[i] : (c_star > 0.0 ? packing_factor(i) : 1.0);
    fsum += fi;
    const double fmag = c_star > 0.0 ? m * accel * fi : m * accel;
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
    if (theta) {
      const double c = cos(theta[i]), sn = sin(theta[i]);
      const double fx = s * (c * v[i][0] - sn * v[i][1]);
      const double fy = s * (sn * v[i][0] + c * v[i][1]);
      f[i][0] += fx;
      f[i][1] += fy;
      power += fx * v[i][0] + fy * v[i][1];
      continue;
    }
    f[i][0] += s * v[i][0];
    f[i][1] += s * v[i][1];
    if (dim3) f[i][2] += s * v[i][2];
    power += fmag * vnorm;
  }
  local_tally[0] = power;
  local_tally[1] = nrest;
  local_tally[2] = fsum;
  reduced_step = -1;
}

void FixSelfProp::reduce_tallies()
{
  if (reduced_step == update->ntimestep) return;
  MPI_Allreduce(local_tally, global_tally, 3, MPI_DOUBLE, MPI_SUM, world);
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

double FixSelfProp::memory_usage()
{
  return (static_cast<double>(atom->nmax) * nperatom + maxarea) * sizeof(double);
}

void FixSelfProp::grow_arrays(int nmax)
{
  if (rot_diff > 0.0) memory->grow(theta, nmax, "selfprop:theta");
  if (density_every > 1) memory->grow(fheld, nmax, "selfprop:fheld");
}

void FixSelfProp::copy_arrays(int i, int j, int /*delflag*/)
{
  if (theta) theta[j] = theta[i];
  if (fheld) fheld[j] = fheld[i];
}

void FixSelfProp::set_arrays(int i)
{
  if (theta) theta[i] = 0.0;
  if (fheld) fheld[i] = -1.0;
  fheld_unset = true;
}

int FixSelfProp::pack_exchange(int i, double *buf)
{
  int m = 0;
  if (theta) buf[m++] = theta[i];
  if (fheld) buf[m++] = fheld[i];
  return m;
}

int FixSelfProp::unpack_exchange(int nlocal, double *buf)
{
  int m = 0;
  if (theta) theta[nlocal] = buf[m++];
  if (fheld) {
    fheld[nlocal] = buf[m++];
    // a disk created and moved to this rank before its first update
    if (fheld[nlocal] < 0.0) fheld_unset = true;
  }
  return m;
}

int FixSelfProp::pack_restart(int i, double *buf)
{
  // LAMMPS's per-atom restart layout: the count of values first, this one included;
  // then theta, then the held factor (a noise-only file keeps the layout it had)
  int m = 1;
  if (theta) buf[m++] = theta[i];
  if (fheld) buf[m++] = fheld[i];
  buf[0] = m;
  return m;
}

void FixSelfProp::unpack_restart(int nlocal, int nth)
{
  double **extra = atom->extra;
  int m = 0;
  for (int i = 0; i < nth; i++) m += static_cast<int>(extra[nlocal][m]);
  const int n = static_cast<int>(extra[nlocal][m]) - 1;
  // a file from a fix with other options: which value is which cannot be told apart
  if (n != nperatom)
    error->one(FLERR, "Fix selfprop {}: the restart file keeps {} per-atom value(s), this fix {}: define it "
               "with the noise and density every options the file was written with", id, n, nperatom);
  m++;
  if (theta) theta[nlocal] = extra[nlocal][m++];
  if (fheld) fheld[nlocal] = extra[nlocal][m++];
  fheld_unset = true;
}
