// Native CPU list maintenance of ONE copy: the Verlet half list (the neighbour build) and the near-contact
// list (its compaction at a refresh), the same lists as jaxdem.physics.neighbors computes in JAX, called
// as XLA FFI custom calls (jaxdem/physics/native/__init__.py builds and registers them with pair_forces.cc).
//
// VerletPairs: x (S, 3), radius (S,), body (S,) int32, skin (1,) -> i, j (P,) int32, n_pairs () int32.
//   Every pair i < j of different bodies with |x_j - x_i|^2 < cut^2, cut = (r_i + skin/2) + (r_j + skin/2):
//   the test of neighbors.build_pairs in the same arithmetic, so the same list; written sorted by the key
//   i * S + j (padding i = j = 0); n_pairs is the true number (may exceed P: the caller flags the overflow).
//   The search is clump-level: the bounding sphere of every body (its spheres grouped by body id), the body
//   pairs within the skin through a cell grid of its own over the body centres (no cell capacity, nothing to
//   overflow; 27 cells about each body's), then the sphere pairs of those body pairs; a sphere is a body of one.
// NearList: x (S, 3), radius (S,), i, j (P,) int32, n_pairs () int32, hist_t, hist_r (P, 3) in Verlet order,
//   contact_skin (1,) -> c, ci, cj (Pn,) int32, n_c () int32, hist_t, hist_r (Pn, 3) in near order.
//   neighbors.contact_list and step._select_near: the listed slots k < n_pairs with
//   |x_j - x_i|^2 < cut^2, cut = (r_i + r_j) + contact_skin, compacted in slot order (padding: c = P,
//   ci = cj = 0, zero history), their spheres and their histories gathered.
// WallLists: see its function (the compaction of build_wall_lists).
// No arithmetic beyond the tests: the same flags as pair_forces.cc (no contraction) keep them IEEE.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

//: at most this many cells per axis (a sphere far from the rest widens the cells instead)
constexpr int64_t kMaxCellsPerAxis = 512;

// A uniform cell grid over points: cells of edge >= h over the bounding box of the finite points (at most
// kMaxCellsPerAxis per axis: a point far from the rest widens the cells), the points of each cell listed in
// ascending order (CSR: start (C + 1), order (n)).
struct Grid {
  double lo[3], h;
  int64_t n[3];
  std::vector<int32_t> cell, start, order;

  Grid(const std::vector<double>& p, double edge) {  // p: 3 n coordinates
    const int64_t np = static_cast<int64_t>(p.size() / 3);
    double hi[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (int a = 0; a < 3; ++a) lo[a] = HUGE_VAL;
    for (int64_t s = 0; s < np; ++s)
      for (int a = 0; a < 3; ++a)
        if (std::isfinite(p[3 * s + a])) {
          lo[a] = std::min(lo[a], p[3 * s + a]);
          hi[a] = std::max(hi[a], p[3 * s + a]);
        }
    h = edge > 0 ? edge : 1.0;
    for (int a = 0; a < 3; ++a) {
      if (!(hi[a] >= lo[a])) lo[a] = hi[a] = 0.0;
      h = std::max(h, (hi[a] - lo[a]) / static_cast<double>(kMaxCellsPerAxis - 1));
    }
    for (int a = 0; a < 3; ++a) n[a] = static_cast<int64_t>(std::floor((hi[a] - lo[a]) / h)) + 1;
    const int64_t C = n[0] * n[1] * n[2];
    cell.resize(np);
    start.assign(C + 1, 0);
    order.resize(np);
    for (int64_t s = 0; s < np; ++s) {
      int64_t ijk[3];
      for (int a = 0; a < 3; ++a) {
        const double v = p[3 * s + a];
        const int64_t k = std::isfinite(v) ? static_cast<int64_t>(std::floor((v - lo[a]) / h)) : 0;
        ijk[a] = std::min(std::max<int64_t>(k, 0), n[a] - 1);
      }
      cell[s] = static_cast<int32_t>((ijk[0] * n[1] + ijk[1]) * n[2] + ijk[2]);
      ++start[cell[s] + 1];
    }
    for (int64_t c = 0; c < C; ++c) start[c + 1] += start[c];
    std::vector<int32_t> fill(start.begin(), start.end() - 1);
    for (int64_t s = 0; s < np; ++s) order[fill[cell[s]]++] = static_cast<int32_t>(s);
  }

  // f(t) for every point t of the 27 cells about point s's cell
  template <typename F>
  void around(int64_t s, F&& f) const {
    const int64_t c = cell[s];
    const int64_t cx = c / (n[1] * n[2]), cy = (c / n[2]) % n[1], cz = c % n[2];
    for (int64_t ax = std::max<int64_t>(cx - 1, 0); ax <= std::min(cx + 1, n[0] - 1); ++ax)
      for (int64_t ay = std::max<int64_t>(cy - 1, 0); ay <= std::min(cy + 1, n[1] - 1); ++ay)
        for (int64_t az = std::max<int64_t>(cz - 1, 0); az <= std::min(cz + 1, n[2] - 1); ++az) {
          const int64_t nc = (ax * n[1] + ay) * n[2] + az;
          for (int32_t q = start[nc]; q < start[nc + 1]; ++q) f(order[q]);
        }
  }
};

template <ffi::DataType DT>
ffi::Error VerletPairsImpl(ffi::Buffer<DT> x, ffi::Buffer<DT> radius, ffi::Buffer<ffi::S32> body,
                           ffi::Buffer<DT> skin_buf, ffi::ResultBuffer<ffi::S32> out_i,
                           ffi::ResultBuffer<ffi::S32> out_j, ffi::ResultBuffer<ffi::S32> out_n) {
  using T = ffi::NativeType<DT>;
  const int64_t S = radius.element_count(), P = out_i->element_count();
  if (x.element_count() != 3 * S || body.element_count() != S)
    return ffi::Error::InvalidArgument("x (S, 3), radius (S,) and body (S,) disagree");
  if (out_j->element_count() != P) return ffi::Error::InvalidArgument("i and j must have one length");
  const T* xs = x.typed_data();
  const T* r = radius.typed_data();
  const int32_t* b = body.typed_data();
  const T skin = skin_buf.typed_data()[0];
  int32_t* oi = out_i->typed_data();
  int32_t* oj = out_j->typed_data();
  std::memset(oi, 0, sizeof(int32_t) * P);
  std::memset(oj, 0, sizeof(int32_t) * P);
  out_n->typed_data()[0] = 0;
  if (S < 2) return ffi::Error::Success();
  // the bodies as groups of spheres (CSR over body ids; ids need not be contiguous)
  int32_t bmin = INT32_MAX, bmax = INT32_MIN;
  for (int64_t s = 0; s < S; ++s) {
    bmin = std::min(bmin, b[s]);
    bmax = std::max(bmax, b[s]);
  }
  const int64_t NB = static_cast<int64_t>(bmax) - bmin + 1;
  std::vector<int32_t> bstart(NB + 1, 0), members(S);
  for (int64_t s = 0; s < S; ++s) ++bstart[b[s] - bmin + 1];
  for (int64_t g = 0; g < NB; ++g) bstart[g + 1] += bstart[g];
  {
    std::vector<int32_t> fill(bstart.begin(), bstart.end() - 1);
    for (int64_t s = 0; s < S; ++s) members[fill[b[s] - bmin]++] = static_cast<int32_t>(s);
  }
  // bounding sphere of every body (double): centre = mean of its sphere centres, radius = max |x - c| + r
  std::vector<double> centre(3 * NB, 0.0), bound(NB, -1.0);
  double bound_max = 0.0;
  for (int64_t g = 0; g < NB; ++g) {
    const int64_t m = bstart[g + 1] - bstart[g];
    if (!m) continue;
    for (int32_t q = bstart[g]; q < bstart[g + 1]; ++q)
      for (int a = 0; a < 3; ++a) centre[3 * g + a] += xs[3 * members[q] + a];
    for (int a = 0; a < 3; ++a) centre[3 * g + a] /= static_cast<double>(m);
    for (int32_t q = bstart[g]; q < bstart[g + 1]; ++q) {
      double d2 = 0.0;
      for (int a = 0; a < 3; ++a) {
        const double d = static_cast<double>(xs[3 * members[q] + a]) - centre[3 * g + a];
        d2 += d * d;
      }
      bound[g] = std::max(bound[g], std::sqrt(d2) + static_cast<double>(r[members[q]]));
    }
    bound_max = std::max(bound_max, bound[g]);
  }
  // body pairs whose bounding spheres come within the skin (a relative margin: the sphere test below is done
  // in T, this one in double, so no listable sphere pair can be lost to rounding); then their sphere pairs
  const double bskin = static_cast<double>(skin) * (1.0 + 1e-3) + 1e-6 * bound_max;
  const Grid grid(centre, 2.0 * bound_max + bskin);
  std::vector<T> reach(S);
  for (int64_t s = 0; s < S; ++s) reach[s] = r[s] + T(0.5) * skin;  // r + skin / 2, as build_pairs' table
  std::vector<int32_t> pi, pj;
  pi.reserve(static_cast<size_t>(P));
  pj.reserve(static_cast<size_t>(P));
  for (int64_t g = 0; g < NB; ++g) {
    if (bound[g] < 0) continue;
    grid.around(g, [&](int32_t e) {
      if (e <= g || bound[e] < 0) return;
      double d2 = 0.0;
      for (int a = 0; a < 3; ++a) {
        const double d = centre[3 * e + a] - centre[3 * g + a];
        d2 += d * d;
      }
      const double cut_b = bound[g] + bound[e] + bskin;
      if (d2 >= cut_b * cut_b) return;
      for (int32_t qa = bstart[g]; qa < bstart[g + 1]; ++qa) {
        const int32_t u = members[qa];
        // sphere u against body e's bounding sphere first (double, with the margin): most rows end here
        double du2 = 0.0;
        for (int a = 0; a < 3; ++a) {
          const double d = centre[3 * e + a] - static_cast<double>(xs[3 * u + a]);
          du2 += d * d;
        }
        const double cut_u = static_cast<double>(r[u]) + bound[e] + bskin;
        if (du2 >= cut_u * cut_u) continue;
        for (int32_t qb = bstart[e]; qb < bstart[e + 1]; ++qb) {
          const int32_t v = members[qb];
          const int32_t s = std::min(u, v), t = std::max(u, v);
          // the expression of build_pairs: d = x_j - x_i, dot3(d, d) < cut * cut, cut = reach_i + reach_j
          const T ddx = xs[3 * t] - xs[3 * s], ddy = xs[3 * t + 1] - xs[3 * s + 1], ddz = xs[3 * t + 2] - xs[3 * s + 2];
          const T cut = reach[s] + reach[t];
          if (ddx * ddx + ddy * ddy + ddz * ddz < cut * cut) {
            pi.push_back(s);
            pj.push_back(t);
          }
        }
      }
    });
  }
  // sorted by the key i * S + j: a counting sort by i, then each sphere's few partners sorted
  const int64_t count = static_cast<int64_t>(pi.size());
  std::vector<int32_t> row(S + 1, 0), sorted_j(count);
  for (int64_t k = 0; k < count; ++k) ++row[pi[k] + 1];
  for (int64_t s = 0; s < S; ++s) row[s + 1] += row[s];
  {
    std::vector<int32_t> fill(row.begin(), row.end() - 1);
    for (int64_t k = 0; k < count; ++k) sorted_j[fill[pi[k]]++] = pj[k];
  }
  for (int64_t s = 0; s < S; ++s) {
    std::sort(sorted_j.begin() + row[s], sorted_j.begin() + row[s + 1]);
    for (int32_t q = row[s]; q < row[s + 1] && q < P; ++q) {
      oi[q] = static_cast<int32_t>(s);
      oj[q] = sorted_j[q];
    }
  }
  out_n->typed_data()[0] = static_cast<int32_t>(std::min<int64_t>(count, INT32_MAX));
  return ffi::Error::Success();
}

template <ffi::DataType DT>
ffi::Error NearListImpl(ffi::Buffer<DT> x, ffi::Buffer<DT> radius, ffi::Buffer<ffi::S32> vi,
                        ffi::Buffer<ffi::S32> vj, ffi::Buffer<ffi::S32> n_pairs, ffi::Buffer<DT> hist_t,
                        ffi::Buffer<DT> hist_r, ffi::Buffer<DT> skin_buf, ffi::ResultBuffer<ffi::S32> out_c,
                        ffi::ResultBuffer<ffi::S32> out_ci, ffi::ResultBuffer<ffi::S32> out_cj,
                        ffi::ResultBuffer<ffi::S32> out_n, ffi::ResultBuffer<DT> out_ht,
                        ffi::ResultBuffer<DT> out_hr) {
  using T = ffi::NativeType<DT>;
  const int64_t S = radius.element_count(), P = vi.element_count(), Pn = out_c->element_count();
  if (x.element_count() != 3 * S) return ffi::Error::InvalidArgument("x (S, 3) and radius (S,) disagree");
  if (vj.element_count() != P || hist_t.element_count() != 3 * P || hist_r.element_count() != 3 * P)
    return ffi::Error::InvalidArgument("i, j (P,) and the Verlet-ordered histories (P, 3) disagree");
  if (Pn < P) return ffi::Error::InvalidArgument("the near list must be at least as long as the Verlet list");
  const T* xs = x.typed_data();
  const T* r = radius.typed_data();
  const int32_t* pi = vi.typed_data();
  const int32_t* pj = vj.typed_data();
  const T* hti = hist_t.typed_data();
  const T* hri = hist_r.typed_data();
  const T skin = skin_buf.typed_data()[0];
  int32_t* c = out_c->typed_data();
  int32_t* ci = out_ci->typed_data();
  int32_t* cj = out_cj->typed_data();
  T* hto = out_ht->typed_data();
  T* hro = out_hr->typed_data();
  int64_t np = n_pairs.typed_data()[0];
  np = np < 0 ? 0 : (np > P ? P : np);
  int64_t m = 0;
  for (int64_t k = 0; k < np; ++k) {
    const int64_t i = pi[k], j = pj[k];
    if (i < 0 || i >= S || j < 0 || j >= S) continue;
    // contact_list: d = x[j] - x[i], cut = radius[i] + radius[j] + contact_skin, dot3(d, d) < cut * cut
    const T dx = xs[3 * j] - xs[3 * i], dy = xs[3 * j + 1] - xs[3 * i + 1], dz = xs[3 * j + 2] - xs[3 * i + 2];
    const T cut = r[i] + r[j] + skin;
    if (!(dx * dx + dy * dy + dz * dz < cut * cut)) continue;
    c[m] = static_cast<int32_t>(k);
    ci[m] = static_cast<int32_t>(i);
    cj[m] = static_cast<int32_t>(j);
    for (int a = 0; a < 3; ++a) {
      hto[3 * m + a] = hti[3 * k + a];
      hro[3 * m + a] = hri[3 * k + a];
    }
    ++m;
  }
  out_n->typed_data()[0] = static_cast<int32_t>(m);
  for (int64_t q = m; q < Pn; ++q) {
    c[q] = static_cast<int32_t>(P);
    ci[q] = 0;
    cj[q] = 0;
  }
  std::memset(hto + 3 * m, 0, sizeof(T) * 3 * (Pn - m));
  std::memset(hro + 3 * m, 0, sizeof(T) * 3 * (Pn - m));
  return ffi::Error::Success();
}

// WallLists: cand (W, S) bool -> idx (W, K) int32, n (W,) int32, in_list (W, S) bool: neighbors.build_wall_lists'
// compaction of each wall's candidates (ascending sphere index; padding S), their true numbers (may exceed K) and
// which of them found a slot.
ffi::Error WallListsImpl(ffi::Buffer<ffi::PRED> cand, ffi::ResultBuffer<ffi::S32> out_idx,
                         ffi::ResultBuffer<ffi::S32> out_n, ffi::ResultBuffer<ffi::PRED> out_in) {
  auto dims = cand.dimensions();
  auto idims = out_idx->dimensions();
  if (dims.size() != 2 || idims.size() != 2 || idims[0] != dims[0])
    return ffi::Error::InvalidArgument("cand must be (W, S) and idx (W, K)");
  const int64_t W = dims[0], S = dims[1], K = idims[1];
  const bool* c = cand.typed_data();
  int32_t* idx = out_idx->typed_data();
  int32_t* n = out_n->typed_data();
  bool* in = out_in->typed_data();
  for (int64_t w = 0; w < W; ++w) {
    int64_t m = 0;
    for (int64_t s = 0; s < S; ++s) {
      const bool k = c[w * S + s];
      in[w * S + s] = k && m < K;
      if (k) {
        if (m < K) idx[w * K + m] = static_cast<int32_t>(s);
        ++m;
      }
    }
    for (int64_t q = m; q < K; ++q) idx[w * K + q] = static_cast<int32_t>(S);
    n[w] = static_cast<int32_t>(m);
  }
  return ffi::Error::Success();
}

#define JAXDEM_BIND_VERLET(DT)        \
  ffi::Ffi::Bind()                    \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<DT>>()         \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<ffi::S32>>()

#define JAXDEM_BIND_NEAR(DT)          \
  ffi::Ffi::Bind()                    \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<DT>>()         \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<DT>>()         \
      .Ret<ffi::Buffer<DT>>()

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemVerletPairsF32, VerletPairsImpl<ffi::F32>, JAXDEM_BIND_VERLET(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemVerletPairsF64, VerletPairsImpl<ffi::F64>, JAXDEM_BIND_VERLET(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallLists, WallListsImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::PRED>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::S32>>()
                                  .Ret<ffi::Buffer<ffi::PRED>>());
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemNearListF32, NearListImpl<ffi::F32>, JAXDEM_BIND_NEAR(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemNearListF64, NearListImpl<ffi::F64>, JAXDEM_BIND_NEAR(ffi::F64));
