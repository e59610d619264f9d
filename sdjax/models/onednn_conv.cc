// oneDNN's 2-D convolution as three XLA FFI handlers (forward, input gradient, weight
// gradient), in the layouts Flax holds: activations NHWC, kernels HWIO (HWOI for the
// convolution a transposed convolution transposes: attribute `hwoi`), float32.
//
// Built on first use by sdjax/models/onednn.py against the headers of the PyPI wheels
// `onednn-devel-cpu-gomp` (oneDNN) and jaxlib (XLA FFI); see that module for why and how.
//
// oneDNN picks its own kernel layout (format_tag::any: blocked, for AVX-512) and the
// kernel is reordered to and from HWIO around each call; activations stay NHWC, which the
// brgemm convolutions read directly, so no activation is copied.

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <unordered_map>

#include "oneapi/dnnl/dnnl.hpp"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;
using dnnl::memory;
using tag = dnnl::memory::format_tag;
using dt = dnnl::memory::data_type;

namespace {

dnnl::engine& cpu_engine() {
  static dnnl::engine eng(dnnl::engine::kind::cpu, 0);
  return eng;
}

// One convolution's shape: input N, C, H, W; kernel kh, kw, Co; strides; leading
// padding; output Ho, Wo (the trailing padding follows from them); the kernel's layout in
// XLA's buffer (0: HWIO; 1: HWOI, output and input channels swapped, as a transposed
// convolution holds the kernel of the convolution it transposes).
using Key = std::array<int64_t, 14>;

struct Prims {
  dnnl::convolution_forward::primitive_desc fwd_pd;
  dnnl::convolution_forward fwd;
  dnnl::convolution_backward_data::primitive_desc bwd_data_pd;
  dnnl::convolution_backward_data bwd_data;
  dnnl::convolution_backward_weights::primitive_desc bwd_weights_pd;
  dnnl::convolution_backward_weights bwd_weights;
  memory::desc w_user;  // HWIO (or HWOI), as XLA holds it
};

// Descriptors are built once per shape (building one takes longer than some of the
// small convolutions run); XLA may call handlers from several threads at once.
const Prims& prims(const Key& k) {
  static std::mutex mu;
  static std::map<Key, std::unique_ptr<Prims>> cache;
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(k);
  if (it != cache.end()) return *it->second;
  auto [N, C, H, W, kh, kw, Co, sh, sw, pt, pl, Ho, Wo, hwoi] = k;
  const int64_t pb = (Ho - 1) * sh + kh - H - pt, pr = (Wo - 1) * sw + kw - W - pl;
  if (pb < 0 || pr < 0 || pt < 0 || pl < 0)
    throw std::invalid_argument("padding must be >= 0 and the input must end at the last window");
  auto& eng = cpu_engine();
  memory::desc x_md({N, C, H, W}, dt::f32, tag::nhwc);
  memory::desc y_md({N, Co, Ho, Wo}, dt::f32, tag::nhwc);
  memory::desc w_any({Co, C, kh, kw}, dt::f32, tag::any);
  memory::dims strides{sh, sw}, pad_l{pt, pl}, pad_r{pb, pr};
  auto p = std::make_unique<Prims>();
  // Each call gets its own scratchpad (with_scratchpad below), not the library's global
  // one: with that, the gemm-based weight gradient oneDNN picks for tiny maps (2x7, 512
  // channels) crashed in its im2col once enough other primitives had run.
  dnnl::primitive_attr attr;
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  // oneDNN's reorder to its own layout reads either order at no extra cost.
  p->w_user = hwoi ? memory::desc({Co, C, kh, kw}, dt::f32, memory::dims{C, 1, kw * Co * C, Co * C})
                   : memory::desc({Co, C, kh, kw}, dt::f32, tag::hwio);
  p->fwd_pd = dnnl::convolution_forward::primitive_desc(
      eng, dnnl::prop_kind::forward_training, dnnl::algorithm::convolution_direct, x_md,
      w_any, y_md, strides, pad_l, pad_r, attr);
  p->fwd = dnnl::convolution_forward(p->fwd_pd);
  p->bwd_data_pd = dnnl::convolution_backward_data::primitive_desc(
      eng, dnnl::algorithm::convolution_direct, x_md, w_any, y_md, strides, pad_l, pad_r,
      p->fwd_pd, attr);
  p->bwd_data = dnnl::convolution_backward_data(p->bwd_data_pd);
  p->bwd_weights_pd = dnnl::convolution_backward_weights::primitive_desc(
      eng, dnnl::algorithm::convolution_direct, x_md, w_any, y_md, strides, pad_l, pad_r,
      p->fwd_pd, attr);
  p->bwd_weights = dnnl::convolution_backward_weights(p->bwd_weights_pd);
  return *(cache[k] = std::move(p));
}

Key key(ffi::Span<const int64_t> x, ffi::Span<const int64_t> w, ffi::Span<const int64_t> y,
        int64_t sh, int64_t sw, int64_t pt, int64_t pl, int64_t hwoi) {
  if (w[hwoi ? 3 : 2] != x[3] || w[hwoi ? 2 : 3] != y[3])
    throw std::invalid_argument("the kernel's channels do not match the input's and output's");
  return {x[0], x[3], x[1], x[2], w[0], w[1], y[3], sh, sw, pt, pl, y[1], y[2], hwoi != 0};
}

// XLA's kernel `data` (HWIO or HWOI, as `user` says) in the layout `want` (in place when
// it already is).
memory kernel_as(const memory::desc& want, const memory::desc& user, void* data,
                 dnnl::stream& s) {
  auto& eng = cpu_engine();
  memory user_mem(user, eng, data);
  if (want == user) return user_mem;
  memory mem(want, eng);
  dnnl::reorder(user_mem, mem).execute(s, user_mem, mem);
  return mem;
}

// `args` plus a scratchpad of the size `pd` asks for, freed when the call returns.
std::unordered_map<int, memory> with_scratchpad(const dnnl::primitive_desc_base& pd,
                                                std::unordered_map<int, memory> args) {
  args.insert({DNNL_ARG_SCRATCHPAD, memory(pd.scratchpad_desc(), cpu_engine())});
  return args;
}

// One oneDNN call at a time. XLA:CPU runs independent operations on several threads
// (the two encoders' backward passes, say); two oneDNN primitives started at once from two
// of them, each with an OpenMP team as wide as the machine, hung the step here (a weight
// gradient spinning forever on a 2-core machine). Each call already uses every core; one
// thread per call with calls in parallel instead was measured slower (5.0 s a step against
// 4.1-4.5), and oneDNN's TBB build with calls in parallel no faster (see the README).
std::mutex& exec_mutex() {
  static std::mutex mu;
  return mu;
}

// What the calls cost, summed since the library loaded (sdjax_onednn_clock): how many,
// the nanoseconds spent waiting for the lock above and running inside it. A step whose
// oneDNN time is most of its wall time is bound by these kernels, not by XLA.
std::atomic<int64_t> clock_calls{0}, clock_wait_ns{0}, clock_run_ns{0};

int64_t ns_between(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(b - a).count();
}

template <typename F>
ffi::Error guarded(F&& f) {
  try {
    const auto asked = std::chrono::steady_clock::now();
    std::lock_guard<std::mutex> lock(exec_mutex());
    const auto got = std::chrono::steady_clock::now();
    f();
    clock_calls += 1;
    clock_wait_ns += ns_between(asked, got);
    clock_run_ns += ns_between(got, std::chrono::steady_clock::now());
    return ffi::Error::Success();
  } catch (const dnnl::error& e) {
    return ffi::Error(ffi::ErrorCode::kInternal, std::string("oneDNN: ") + e.what());
  } catch (const std::exception& e) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, std::string("sdjax oneDNN convolution: ") + e.what());
  }
}

ffi::Error ConvForward(ffi::Buffer<ffi::F32, 4> x, ffi::Buffer<ffi::F32, 4> w,
                       ffi::ResultBuffer<ffi::F32, 4> y, int64_t sh, int64_t sw, int64_t pt,
                       int64_t pl, int64_t hwoi) {
  return guarded([&] {
    const Prims& p = prims(key(x.dimensions(), w.dimensions(), y->dimensions(), sh, sw, pt, pl, hwoi));
    auto& eng = cpu_engine();
    dnnl::stream s(eng);
    memory x_mem(p.fwd_pd.src_desc(), eng, x.untyped_data());
    memory y_mem(p.fwd_pd.dst_desc(), eng, y->untyped_data());
    memory w_mem = kernel_as(p.fwd_pd.weights_desc(), p.w_user, w.untyped_data(), s);
    p.fwd.execute(s, with_scratchpad(p.fwd_pd, {{DNNL_ARG_SRC, x_mem}, {DNNL_ARG_WEIGHTS, w_mem}, {DNNL_ARG_DST, y_mem}}));
    s.wait();
  });
}

ffi::Error ConvInputGrad(ffi::Buffer<ffi::F32, 4> dy, ffi::Buffer<ffi::F32, 4> w,
                         ffi::ResultBuffer<ffi::F32, 4> dx, int64_t sh, int64_t sw, int64_t pt,
                         int64_t pl, int64_t hwoi) {
  return guarded([&] {
    const Prims& p = prims(key(dx->dimensions(), w.dimensions(), dy.dimensions(), sh, sw, pt, pl, hwoi));
    auto& eng = cpu_engine();
    dnnl::stream s(eng);
    memory dy_mem(p.bwd_data_pd.diff_dst_desc(), eng, dy.untyped_data());
    memory dx_mem(p.bwd_data_pd.diff_src_desc(), eng, dx->untyped_data());
    memory w_mem = kernel_as(p.bwd_data_pd.weights_desc(), p.w_user, w.untyped_data(), s);
    p.bwd_data.execute(s, with_scratchpad(p.bwd_data_pd, {{DNNL_ARG_DIFF_DST, dy_mem}, {DNNL_ARG_WEIGHTS, w_mem},
                                                          {DNNL_ARG_DIFF_SRC, dx_mem}}));
    s.wait();
  });
}

ffi::Error ConvWeightGrad(ffi::Buffer<ffi::F32, 4> x, ffi::Buffer<ffi::F32, 4> dy,
                          ffi::ResultBuffer<ffi::F32, 4> dw, int64_t sh, int64_t sw, int64_t pt,
                          int64_t pl, int64_t hwoi) {
  return guarded([&] {
    const Prims& p = prims(key(x.dimensions(), dw->dimensions(), dy.dimensions(), sh, sw, pt, pl, hwoi));
    auto& eng = cpu_engine();
    dnnl::stream s(eng);
    memory x_mem(p.bwd_weights_pd.src_desc(), eng, x.untyped_data());
    memory dy_mem(p.bwd_weights_pd.diff_dst_desc(), eng, dy.untyped_data());
    // Written in oneDNN's layout, then reordered into XLA's buffer (unless they agree).
    memory user(p.w_user, eng, dw->untyped_data());
    const memory::desc& want = p.bwd_weights_pd.diff_weights_desc();
    memory dw_mem = want == p.w_user ? user : memory(want, eng);
    p.bwd_weights.execute(s, with_scratchpad(p.bwd_weights_pd, {{DNNL_ARG_SRC, x_mem}, {DNNL_ARG_DIFF_DST, dy_mem},
                                                                {DNNL_ARG_DIFF_WEIGHTS, dw_mem}}));
    if (want != p.w_user) dnnl::reorder(dw_mem, user).execute(s, dw_mem, user);
    s.wait();
  });
}

}  // namespace

// The macro below cannot take a template argument list with a comma in it.
using F32x4 = ffi::Buffer<ffi::F32, 4>;

#define SDJAX_CONV_HANDLER(name, fn)             \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(                  \
      name, fn,                                   \
      ffi::Ffi::Bind()                            \
          .Arg<F32x4>()                          \
          .Arg<F32x4>()                          \
          .Ret<F32x4>()                          \
          .Attr<int64_t>("sh")                    \
          .Attr<int64_t>("sw")                    \
          .Attr<int64_t>("pt")                    \
          .Attr<int64_t>("pl")                    \
          .Attr<int64_t>("hwoi"));

SDJAX_CONV_HANDLER(SdjaxConvForward, ConvForward)
SDJAX_CONV_HANDLER(SdjaxConvInputGrad, ConvInputGrad)
SDJAX_CONV_HANDLER(SdjaxConvWeightGrad, ConvWeightGrad)

// The oneDNN version the extension runs, for the benchmark's report.
extern "C" const char* sdjax_onednn_version() {
  static std::string v = [] {
    const dnnl_version_t* d = dnnl_version();
    return std::to_string(d->major) + "." + std::to_string(d->minor) + "." +
           std::to_string(d->patch) + " (" + d->hash + ")";
  }();
  return v.c_str();
}

// The counters above: out[0] calls, out[1] ns waiting for the one-call lock, out[2] ns
// running (the kernels with their kernel reorders).
extern "C" void sdjax_onednn_clock(int64_t* out) {
  out[0] = clock_calls.load();
  out[1] = clock_wait_ns.load();
  out[2] = clock_run_ns.load();
}
