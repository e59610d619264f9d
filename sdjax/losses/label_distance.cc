// The smoothed label distance of L_ss (sdjax.losses.semantic.smoothed_label_distance) and
// its gradient in the sample coordinates, as one XLA FFI handler on the CPU.
//
// Built on first use by sdjax/losses/native.py (sdjax/_native.py) against jaxlib's FFI
// headers; see that module for why. Per target pixel p, with the 3x3 box filter B
// (reflection padding) of the one-hot labels and the bilinear sample at uv (border-
// clamped, as sdjax.sampling.bilinear):
//
//   dist(p)   = 0.5 |B(1_tgt)(p) - bilinear(B(1_src))(uv(p))|^2
//   grad(p)   = d dist / d (u, v)
//
// Neither smoothed map is stored: each corner's smoothed one-hot is the count of its
// 3x3 neighbourhood's labels / 9, formed in a small per-pixel array. XLA:CPU ran the same
// as 19-channel gathers of a box-filtered map (the filter fused into every gather) at
// 30-60 ms per corner and scale at 128x416, batch 4; this takes about 40 ms for all eight
// maps of a scale (4 snippets x 2 sources), value and gradient, on 2 cores.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <thread>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int64_t kMaxClasses = 256;

inline int64_t reflect(int64_t i, int64_t n) {
  if (n == 1) return 0;
  if (i < 0) return -i;
  if (i >= n) return 2 * (n - 1) - i;
  return i;
}

// acc += 9 x (the 3x3 box-filtered one-hot of `lab` at (r, c)), i.e. the label counts of
// its neighbourhood (the caller scales by 1/9 once); labels outside 0..C-1 ("ignore")
// have an all-zero one-hot.
inline void add_box(float* acc, const int32_t* lab, int64_t H, int64_t W, int64_t r, int64_t c, int64_t C) {
  for (int64_t dr = -1; dr <= 1; ++dr) {
    const int32_t* row = lab + reflect(r + dr, H) * W;
    for (int64_t dc = -1; dc <= 1; ++dc) {
      const int32_t l = row[reflect(c + dc, W)];
      if (l >= 0 && l < C) acc[l] += 1.f;
    }
  }
}

// d clip(x, 0, hi) / dx as JAX differentiates jnp.clip (min of max): 1 inside, 0 outside,
// 1/2 on the bounds themselves.
inline float clip_grad(float x, float hi) {
  if (x > 0.f && x < hi) return 1.f;
  if (x == 0.f || x == hi) return 0.5f;
  return 0.f;
}

struct Problem {
  const int32_t* tgt;  // [n, h, w]
  const int32_t* src;  // [n, H, W]
  const float* uv;     // [n, h, w, 2]
  float* dist;         // [n, h, w]
  float* grad;         // [n, h, w, 2]
  int64_t n, h, w, H, W, C;
};

// Rows [r0, r1) of the n * h target rows.
void run_rows(const Problem& P, int64_t r0, int64_t r1) {
  float t[kMaxClasses], a[kMaxClasses], b[kMaxClasses], c[kMaxClasses], d[kMaxClasses];
  const int64_t C = P.C;
  const float ninth = 1.f / 9.f, umax = float(P.W - 1), vmax = float(P.H - 1);
  for (int64_t row = r0; row < r1; ++row) {
    const int64_t e = row / P.h, r = row % P.h;
    const int32_t* T = P.tgt + e * P.h * P.w;
    const int32_t* S = P.src + e * P.H * P.W;
    for (int64_t col = 0; col < P.w; ++col) {
      const int64_t p = row * P.w + col;
      const float u = P.uv[2 * p], v = P.uv[2 * p + 1];
      // The corners as sdjax.sampling._corners: the lower one stops one short of the
      // last row / column, so the upper one always exists.
      const float uc = std::min(std::max(u, 0.f), umax), vc = std::min(std::max(v, 0.f), vmax);
      const float u0 = std::min(std::max(std::floor(uc), 0.f), float(std::max<int64_t>(P.W - 2, 0)));
      const float v0 = std::min(std::max(std::floor(vc), 0.f), float(std::max<int64_t>(P.H - 2, 0)));
      const int64_t iu0 = int64_t(u0), iv0 = int64_t(v0);
      const int64_t iu1 = std::min(iu0 + 1, P.W - 1), iv1 = std::min(iv0 + 1, P.H - 1);
      const float fu = uc - u0, fv = vc - v0;
      std::fill(t, t + C, 0.f), std::fill(a, a + C, 0.f), std::fill(b, b + C, 0.f);
      std::fill(c, c + C, 0.f), std::fill(d, d + C, 0.f);
      add_box(t, T, P.h, P.w, r, col, C);
      add_box(a, S, P.H, P.W, iv0, iu0, C);
      add_box(b, S, P.H, P.W, iv0, iu1, C);
      add_box(c, S, P.H, P.W, iv1, iu0, C);
      add_box(d, S, P.H, P.W, iv1, iu1, C);
      float sq = 0.f, gu = 0.f, gv = 0.f;
      for (int64_t i = 0; i < C; ++i) {
        const float top = a[i] + fu * (b[i] - a[i]), bottom = c[i] + fu * (d[i] - c[i]);
        const float diff = (top + fv * (bottom - top) - t[i]) * ninth;
        sq += diff * diff;
        gu += diff * ((1.f - fv) * (b[i] - a[i]) + fv * (d[i] - c[i]));
        gv += diff * (bottom - top);
      }
      P.dist[p] = 0.5f * sq;
      P.grad[2 * p] = gu * ninth * clip_grad(u, umax);
      P.grad[2 * p + 1] = gv * ninth * clip_grad(v, vmax);
    }
  }
}

// Work shared in chunks of rows between the calling thread and XLA's intra-op pool: the
// caller takes chunks until none is left, a pool thread that comes free joins in, and the
// caller then waits only for chunks already being computed (so a busy pool cannot
// deadlock it). A pool task that starts after the call returned finds no chunk and
// touches nothing but the shared counters.
struct Shared {
  std::atomic<int64_t> next{0}, done{0};
  int64_t chunks = 0, rows_per_chunk = 0, rows = 0;
  Problem problem;
  void work() {
    for (int64_t k; (k = next.fetch_add(1)) < chunks;) {
      run_rows(problem, k * rows_per_chunk, std::min(rows, (k + 1) * rows_per_chunk));
      done.fetch_add(1, std::memory_order_release);
    }
  }
};

ffi::Error LabelDistance(ffi::ThreadPool pool, ffi::Buffer<ffi::S32> tgt, ffi::Buffer<ffi::S32> src,
                         ffi::Buffer<ffi::F32> uv, ffi::ResultBuffer<ffi::F32> dist,
                         ffi::ResultBuffer<ffi::F32> grad, int64_t num_classes) {
  const auto td = tgt.dimensions(), sd = src.dimensions(), ud = uv.dimensions();
  const size_t nd = td.size();
  if (nd < 2 || sd.size() != nd || ud.size() != nd + 1 || ud[nd] != 2)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "sdjax label distance: expected labels [..., h, w], [..., H, W] and uv [..., h, w, 2]");
  if (num_classes < 1 || num_classes > kMaxClasses)
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "sdjax label distance: num_classes must be in 1..256");
  Problem P{tgt.typed_data(), src.typed_data(), uv.typed_data(), dist->typed_data(), grad->typed_data(),
            1, td[nd - 2], td[nd - 1], sd[nd - 2], sd[nd - 1], num_classes};
  for (size_t i = 0; i + 2 < nd; ++i) {
    if (td[i] != sd[i] || td[i] != ud[i])
      return ffi::Error(ffi::ErrorCode::kInvalidArgument, "sdjax label distance: leading dimensions differ");
    P.n *= td[i];
  }
  if (P.H < 1 || P.W < 1) return ffi::Error(ffi::ErrorCode::kInvalidArgument, "sdjax label distance: empty source");
  const int64_t rows = P.n * P.h;
  if (rows == 0 || P.w == 0) return ffi::Error::Success();
  auto shared = std::make_shared<Shared>();
  shared->problem = P;
  shared->rows = rows;
  const int64_t threads = std::max<int64_t>(1, pool.num_threads());
  shared->rows_per_chunk = std::max<int64_t>(1, rows / (4 * threads));
  shared->chunks = (rows + shared->rows_per_chunk - 1) / shared->rows_per_chunk;
  for (int64_t i = 1; i < threads && i < shared->chunks; ++i) pool.Schedule([shared] { shared->work(); });
  shared->work();
  while (shared->done.load(std::memory_order_acquire) < shared->chunks) std::this_thread::yield();
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(SdjaxLabelDistance, LabelDistance,
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::ThreadPool>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Attr<int64_t>("num_classes"));
