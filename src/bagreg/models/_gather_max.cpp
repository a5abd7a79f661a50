// Fused neighbour gather + max-pool for EdgeConv on CPU, and its scatter backward.
//
// forward:  val[i, c] = max_j feats[offs[i, j], c], arg[i, c] = the first j attaining it.
// backward: grad_feats[offs[i, arg[i, c]], c] += grad[i, c].
// The (rows, k, C) gathered tensor is never built; each output row reads its k neighbour rows.
#include <ATen/OpMathType.h>
#include <torch/extension.h>

#include <vector>

// The max of output row i over its k neighbour rows, in ``best`` (C values of the
// accumulation type), written inline in each kernel: the compare-and-keep then vectorises (a
// helper function taking the pointers ran 2-4x slower here, as did tracking the argmax inside
// the same loop).
#define BAGREG_ROW_MAX                                                          \
  const scalar_t* row = f + o[i * k] * C;                                       \
  for (int64_t c = 0; c < C; ++c) bp[c] = static_cast<acc_t>(row[c]);           \
  for (int64_t j = 1; j < k; ++j) {                                             \
    row = f + o[i * k + j] * C;                                                 \
    for (int64_t c = 0; c < C; ++c) {                                           \
      const acc_t x = static_cast<acc_t>(row[c]);                               \
      bp[c] = x > bp[c] ? x : bp[c];                                            \
    }                                                                           \
  }

// forward with the argmax, in two passes: the max, then the first neighbour equal to it
// (from the last back, then neighbour 0).
std::vector<torch::Tensor> gather_max_forward(torch::Tensor feats, torch::Tensor offs) {
  TORCH_CHECK(feats.dim() == 2 && offs.dim() == 2, "feats (R, C) and offs (M, k) expected");
  TORCH_CHECK(offs.size(1) <= 255, "at most 255 neighbours");
  feats = feats.contiguous();
  offs = offs.contiguous().to(torch::kLong);
  const int64_t M = offs.size(0), k = offs.size(1), C = feats.size(1);
  auto val = torch::empty({M, C}, feats.options());
  auto arg = torch::empty({M, C}, feats.options().dtype(torch::kUInt8));
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kBFloat16, at::kHalf, feats.scalar_type(), "gather_max", [&] {
    const scalar_t* f = feats.data_ptr<scalar_t>();
    const int64_t* o = offs.data_ptr<int64_t>();
    scalar_t* v = val.data_ptr<scalar_t>();
    uint8_t* a = arg.data_ptr<uint8_t>();
    at::parallel_for(0, M, 256, [&](int64_t begin, int64_t end) {
      using acc_t = at::opmath_type<scalar_t>;  // float for float/bf16/half, double for double
      std::vector<acc_t> best(C);
      for (int64_t i = begin; i < end; ++i) {
        acc_t* __restrict bp = best.data();
        BAGREG_ROW_MAX
        uint8_t* __restrict ai = a + i * C;
        for (int64_t c = 0; c < C; ++c) ai[c] = 0;
        for (int64_t j = k - 1; j >= 0; --j) {
          row = f + o[i * k + j] * C;
          const uint8_t jb = static_cast<uint8_t>(j);
          for (int64_t c = 0; c < C; ++c) ai[c] = static_cast<acc_t>(row[c]) == bp[c] ? jb : ai[c];
        }
        scalar_t* vi = v + i * C;
        for (int64_t c = 0; c < C; ++c) vi[c] = static_cast<scalar_t>(bp[c]);
      }
    });
  });
  return {val, arg};
}

// forward without the argmax: for inference, where no gradient flows back.
torch::Tensor gather_max_values(torch::Tensor feats, torch::Tensor offs) {
  TORCH_CHECK(feats.dim() == 2 && offs.dim() == 2, "feats (R, C) and offs (M, k) expected");
  feats = feats.contiguous();
  offs = offs.contiguous().to(torch::kLong);
  const int64_t M = offs.size(0), k = offs.size(1), C = feats.size(1);
  auto val = torch::empty({M, C}, feats.options());
  AT_DISPATCH_FLOATING_TYPES_AND2(at::kBFloat16, at::kHalf, feats.scalar_type(), "gather_max", [&] {
    const scalar_t* f = feats.data_ptr<scalar_t>();
    const int64_t* o = offs.data_ptr<int64_t>();
    scalar_t* v = val.data_ptr<scalar_t>();
    at::parallel_for(0, M, 256, [&](int64_t begin, int64_t end) {
      using acc_t = at::opmath_type<scalar_t>;
      std::vector<acc_t> best(C);
      for (int64_t i = begin; i < end; ++i) {
        acc_t* __restrict bp = best.data();
        BAGREG_ROW_MAX
        scalar_t* vi = v + i * C;
        for (int64_t c = 0; c < C; ++c) vi[c] = static_cast<scalar_t>(bp[c]);
      }
    });
  });
  return val;
}

torch::Tensor gather_max_backward(torch::Tensor grad, torch::Tensor offs, torch::Tensor arg,
                                  int64_t rows) {
  grad = grad.contiguous().to(torch::kFloat);
  offs = offs.contiguous().to(torch::kLong);
  arg = arg.contiguous();
  const int64_t M = offs.size(0), k = offs.size(1), C = grad.size(1);
  auto out = torch::zeros({rows, C}, grad.options());
  const float* g = grad.data_ptr<float>();
  const int64_t* o = offs.data_ptr<int64_t>();
  const uint8_t* a = arg.data_ptr<uint8_t>();
  float* r = out.data_ptr<float>();
  // Serial: rows are written by many neighbours, and on two cores the scatter is cheap.
  for (int64_t i = 0; i < M; ++i) {
    const float* gi = g + i * C;
    const uint8_t* ai = a + i * C;
    const int64_t* oi = o + i * k;
    for (int64_t c = 0; c < C; ++c) r[oi[ai[c]] * C + c] += gi[c];
  }
  return out;
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("forward", &gather_max_forward, "gather + max over neighbours, with the argmax");
  m.def("values", &gather_max_values, "gather + max over neighbours");
  m.def("backward", &gather_max_backward, "scatter of the max-pool gradient");
}
