// Fused CPU selective scan (forward and hand-written backward) for perception.ops.selective_scan.
//
// Core recurrence only: y_t = <C_t, h_t>, h_t = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t;
// with `reverse` the sequence is scanned from its end (h_t depends on h_{t+1}), as the backward Mamba direction needs.
// delta is already softplus'ed / biased, the D skip and the z gate are applied by autograd in Python.
// Layouts: u, delta (Bt, D, L) contiguous; A (D, N); Bm, Cm (Bt, L, N) contiguous (time-major, N fastest).
// Parallel over (batch, channel) rows with at::parallel_for (torch's intra-op threads).
#include <torch/extension.h>
#include <ATen/Parallel.h>
#include <cmath>
#include <mutex>
#include <vector>

template <typename T>
static void scan_fwd_kernel(const T* u, const T* dl, const T* A, const T* Bm, const T* Cm, T* y,
                            int64_t Bt, int64_t D, int64_t L, int64_t N, bool reverse) {
  at::parallel_for(0, Bt * D, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> h(N), a(N);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / D, d = row % D;
      const T* ur = u + row * L;
      const T* dr = dl + row * L;
      const T* Ad = A + d * N;
      const T* Bb = Bm + b * L * N;
      const T* Cb = Cm + b * L * N;
      T* yr = y + row * L;
      std::fill(h.begin(), h.end(), T(0));
      for (int64_t s = 0; s < L; ++s) {
        const int64_t t = reverse ? L - 1 - s : s;
        const T dt = dr[t], du = dt * ur[t];
        const T* Bt_ = Bb + t * N;
        const T* Ct_ = Cb + t * N;
        T acc = 0;
#pragma omp simd
        for (int64_t n = 0; n < N; ++n) a[n] = std::exp(dt * Ad[n]);
#pragma omp simd reduction(+ : acc)
        for (int64_t n = 0; n < N; ++n) {
          h[n] = a[n] * h[n] + du * Bt_[n];
          acc += Ct_[n] * h[n];
        }
        yr[t] = acc;
      }
    }
  });
}

template <typename T>
static void scan_bwd_kernel(const T* u, const T* dl, const T* A, const T* Bm, const T* Cm, const T* gy,
                            T* gu, T* gdl, T* gA, T* gB, T* gC, int64_t Bt, int64_t D, int64_t L, int64_t N,
                            bool reverse) {
  std::mutex mtx;
  at::parallel_for(0, Bt * D, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> hs((L + 1) * N), g(N), lB(Bt * L * N, T(0)), lC(Bt * L * N, T(0)), lA(D * N, T(0));
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / D, d = row % D;
      const T* ur = u + row * L;
      const T* dr = dl + row * L;
      const T* Ad = A + d * N;
      const T* Bb = Bm + b * L * N;
      const T* Cb = Cm + b * L * N;
      const T* gyr = gy + row * L;
      T* gur = gu + row * L;
      T* gdr = gdl + row * L;
      T* lBb = lB.data() + b * L * N;
      T* lCb = lC.data() + b * L * N;
      T* lAd = lA.data() + d * N;
      // forward again, keeping every state in scan order: hs[s + 1] = h after step s, hs[0] = 0
      std::fill(hs.begin(), hs.begin() + N, T(0));
      for (int64_t s = 0; s < L; ++s) {
        const int64_t t = reverse ? L - 1 - s : s;
        const T dt = dr[t], du = dt * ur[t];
        const T* hp = hs.data() + s * N;
        T* hc = hs.data() + (s + 1) * N;
        const T* Bt_ = Bb + t * N;
#pragma omp simd
        for (int64_t n = 0; n < N; ++n) hc[n] = std::exp(dt * Ad[n]) * hp[n] + du * Bt_[n];
      }
      // backward: g = dL/dh after step s, accumulated from the output of step s and the state of step s + 1
      std::fill(g.begin(), g.end(), T(0));
      T a_next_dt = 0;  // delta of step s + 1, to rebuild its a = exp(delta A)
      for (int64_t s = L - 1; s >= 0; --s) {
        const int64_t t = reverse ? L - 1 - s : s;
        const T dt = dr[t], ut = ur[t], gyt = gyr[t];
        const T* hp = hs.data() + s * N;
        const T* hc = hs.data() + (s + 1) * N;
        const T* Bt_ = Bb + t * N;
        const T* Ct_ = Cb + t * N;
        T* gBt = lBb + t * N;
        T* gCt = lCb + t * N;
        T gdt = 0, gut = 0;
        const bool has_next = s + 1 < L;
#pragma omp simd reduction(+ : gdt, gut)
        for (int64_t n = 0; n < N; ++n) {
          const T an = has_next ? std::exp(a_next_dt * Ad[n]) : T(0);
          const T gn = gyt * Ct_[n] + an * g[n];
          g[n] = gn;
          gCt[n] += gyt * hc[n];
          const T a = std::exp(dt * Ad[n]);
          const T ga = gn * hp[n];  // dL/da_t
          gdt += ga * a * Ad[n] + gn * Bt_[n] * ut;
          lAd[n] += ga * a * dt;
          gBt[n] += gn * dt * ut;
          gut += gn * dt * Bt_[n];
        }
        gdr[t] = gdt;
        gur[t] = gut;
        a_next_dt = dt;
      }
    }
    std::lock_guard<std::mutex> lock(mtx);
    for (int64_t i = 0; i < Bt * L * N; ++i) {
      gB[i] += lB[i];
      gC[i] += lC[i];
    }
    for (int64_t i = 0; i < D * N; ++i) gA[i] += lA[i];
  });
}

static void check_inputs(const torch::Tensor& u, const torch::Tensor& dl, const torch::Tensor& A,
                         const torch::Tensor& Bm, const torch::Tensor& Cm) {
  TORCH_CHECK(u.dim() == 3 && dl.sizes() == u.sizes(), "u and delta must be (B, D, L) of the same shape");
  TORCH_CHECK(A.dim() == 2 && A.size(0) == u.size(1), "A must be (D, N)");
  TORCH_CHECK(Bm.dim() == 3 && Bm.size(0) == u.size(0) && Bm.size(1) == u.size(2) && Bm.size(2) == A.size(1),
              "B must be (B, L, N)");
  TORCH_CHECK(Cm.sizes() == Bm.sizes(), "C must be (B, L, N)");
  for (const auto* t : {&u, &dl, &A, &Bm, &Cm}) {
    TORCH_CHECK(t->is_contiguous() && !t->is_cuda() && t->scalar_type() == u.scalar_type(),
                "inputs must be contiguous CPU tensors of one dtype");
  }
}

torch::Tensor scan_fwd(torch::Tensor u, torch::Tensor dl, torch::Tensor A, torch::Tensor Bm, torch::Tensor Cm,
                       bool reverse) {
  check_inputs(u, dl, A, Bm, Cm);
  auto y = torch::empty_like(u);
  AT_DISPATCH_FLOATING_TYPES(u.scalar_type(), "scan_fwd", [&] {
    scan_fwd_kernel<scalar_t>(u.data_ptr<scalar_t>(), dl.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(),
                              Bm.data_ptr<scalar_t>(), Cm.data_ptr<scalar_t>(), y.data_ptr<scalar_t>(), u.size(0),
                              u.size(1), u.size(2), A.size(1), reverse);
  });
  return y;
}

std::vector<torch::Tensor> scan_bwd(torch::Tensor u, torch::Tensor dl, torch::Tensor A, torch::Tensor Bm,
                                    torch::Tensor Cm, torch::Tensor gy, bool reverse) {
  check_inputs(u, dl, A, Bm, Cm);
  gy = gy.contiguous();
  auto gu = torch::empty_like(u), gdl = torch::empty_like(dl);
  auto gA = torch::zeros_like(A), gB = torch::zeros_like(Bm), gC = torch::zeros_like(Cm);
  AT_DISPATCH_FLOATING_TYPES(u.scalar_type(), "scan_bwd", [&] {
    scan_bwd_kernel<scalar_t>(u.data_ptr<scalar_t>(), dl.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(),
                              Bm.data_ptr<scalar_t>(), Cm.data_ptr<scalar_t>(), gy.data_ptr<scalar_t>(),
                              gu.data_ptr<scalar_t>(), gdl.data_ptr<scalar_t>(), gA.data_ptr<scalar_t>(),
                              gB.data_ptr<scalar_t>(), gC.data_ptr<scalar_t>(), u.size(0), u.size(1), u.size(2),
                              A.size(1), reverse);
  });
  return {gu, gdl, gA, gB, gC};
}
