// The LipsNet training step as one C++ autograd node: K(x), f(x), ||J_f(x)||_F and
//
//     out = K f(x) / (||J_f(x)||_F + eps),
//
// forward and backward written out with ATen calls. It is the same arithmetic as the autograd
// path of lipsnet/jacobian.py (PLMLP.forward_with_factors, PLMLP.rows / _fold) and the tests
// pin its gradients to autograd's; in C++ each of the ~80 small operations of a step costs about
// 1 us less than when issued from Python, which at the paper's sizes is a third of the step.
//
// J_f = W_n D_{n-1} W_{n-1} ... D_1 W_1 (D_i: 0/1 or slope masks, constant almost everywhere),
// computed output-first: the first step is folded, W_n D_{n-1} W_{n-1} = reshape(d @ T) with the
// batch-free T[j] = W_n[:, j] (x) W_{n-1}[j, :]; every later step is a masked product and a 2-D
// matmul. The backward reads those products backwards (masks constant) and adds the MLP's own
// backward for f(x) and K's; the penalty's gradient coef * K joins K's gradient here.
//
// Loaded (compiled once and cached) by lipsnet/fused.py; see its docstring for the scope.

#include <torch/extension.h>

#include <vector>

using torch::Tensor;
using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

namespace lipsnet {

enum FKind : int64_t { kRelu = 0, kLeaky = 1, kHardtanh = 2 };
enum KKind : int64_t { kTanh = 0, kKRelu = 1, kSigmoid = 2, kKLeaky = 3, kSoftplus = 4, kIdentity = 5 };
enum KMode : int64_t { kGiven = 0, kScalar = 1, kNet = 2 };

// Activation of the K network and what its backward needs.
std::pair<Tensor, Tensor> k_act(int64_t kind, double arg, const Tensor& z) {
  switch (kind) {
    case kTanh: { auto h = z.tanh(); return {h, h}; }
    case kKRelu: { auto h = z.relu(); return {h, h}; }
    case kSigmoid: { auto h = z.sigmoid(); return {h, h}; }
    case kKLeaky: return {at::leaky_relu(z, arg), z};
    case kSoftplus: return {at::softplus(z, 1.0, 20.0), z};
    default: return {z, z};
  }
}

// The same backward formulas autograd uses, so the gradients match it exactly.
Tensor k_act_backward(int64_t kind, double arg, const Tensor& g, const Tensor& saved) {
  switch (kind) {
    case kTanh: return at::tanh_backward(g, saved);
    case kKRelu: return at::threshold_backward(g, saved, 0);
    case kSigmoid: return at::sigmoid_backward(g, saved);
    case kKLeaky: return at::leaky_relu_backward(g, saved, arg, false);
    case kSoftplus: return at::softplus_backward(g, saved, 1.0, 20.0);
    default: return g;
  }
}

void acc_mm(std::vector<Tensor>& gw, size_t i, const Tensor& a, const Tensor& b) {
  gw[i] = gw[i].defined() ? gw[i].addmm_(a, b) : at::mm(a, b);
}

// Shown as grad_fn torch::autograd::CppNode<lipsnet::LipsNetMGN>.
struct LipsNetMGN : public torch::autograd::Function<LipsNetMGN> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, at::TensorList f_params,
                        std::vector<int64_t> f_kinds, std::vector<double> f_args,
                        const std::optional<Tensor>& k_given, at::TensorList k_params,
                        std::vector<int64_t> k_kinds, std::vector<double> k_args, int64_t k_mode,
                        double eps, double coef) {
    const int64_t n_lin = static_cast<int64_t>(f_params.size()) / 2;
    std::vector<Tensor> ws;
    for (int64_t i = 0; i < n_lin; ++i) ws.push_back(f_params[2 * i]);

    // K(x)
    Tensor k;
    std::vector<Tensor> k_in, k_saved;
    if (k_mode == kGiven) {
      k = k_given.value();
    } else if (k_mode == kScalar) {
      k = at::softplus(k_params[0], 1.0, 20.0);
    } else {
      Tensor h = x;
      for (size_t j = 0; j < k_kinds.size(); ++j) {
        auto z = at::addmm(k_params[2 * j + 1], h, k_params[2 * j].t());
        auto out = k_act(k_kinds[j], k_args[j], z);
        k_in.push_back(h);
        k_saved.push_back(out.second);
        h = out.first;
      }
      k = h;
    }

    // f(x), the masks, and the inputs of every Linear
    std::vector<Tensor> inputs, factors;
    Tensor h = x;
    for (int64_t i = 0; i < n_lin - 1; ++i) {
      inputs.push_back(h);
      auto z = at::addmm(f_params[2 * i + 1], h, ws[i].t());
      if (f_kinds[i] == kRelu) {
        h = z.relu_();
        factors.push_back(h.sign());  // h >= 0: sign(h) = 1 iff z > 0
      } else if (f_kinds[i] == kLeaky) {
        const double slope = f_args[2 * i];
        factors.push_back(at::ones_like(z).masked_fill_(z <= 0, slope));
        h = at::leaky_relu(z, slope);
      } else {
        const double lo = f_args[2 * i], hi = f_args[2 * i + 1];
        factors.push_back(((z > lo) & (z < hi)).to(z.scalar_type()));
        h = at::hardtanh(z, lo, hi);
      }
    }
    inputs.push_back(h);
    auto y = at::addmm(f_params[2 * n_lin - 1], h, ws[n_lin - 1].t());

    // J_f's rows: the folded first step, then masked products and matmuls
    const int64_t batch = x.size(0), k_out = ws[n_lin - 1].size(0);
    const int64_t d = ws[n_lin - 1].size(1), c = ws[n_lin - 2].size(1);
    auto st = ws[n_lin - 1].t().contiguous().unsqueeze(-1);  // (d, k, 1)
    auto m3 = ws[n_lin - 2].unsqueeze(1);                     // (d, 1, c)
    auto s = at::mm(factors[n_lin - 2], (st * m3).reshape({d, k_out * c})).view({batch, k_out, c});
    std::vector<Tensor> masks, operands;  // per later step, from the output end
    for (int64_t i = n_lin - 3; i >= 0; --i) {
      auto du = factors[i].unsqueeze(1);
      auto s2 = (s * du).view({-1, factors[i].size(1)});
      masks.push_back(du);
      operands.push_back(s2);
      s = at::mm(s2, ws[i]).view({batch, k_out, ws[i].size(1)});
    }
    auto rows = s.view({batch, -1});
    auto n = at::linalg_vector_norm(rows, 2, {1}, true);
    auto inv = (n + eps).reciprocal_();
    auto r = k * inv;

    std::vector<Tensor> to_save = ws;
    if (k_mode == kScalar) to_save.push_back(k_params[0]);
    if (k_mode == kNet)
      for (size_t j = 0; j < k_kinds.size(); ++j) to_save.push_back(k_params[2 * j]);
    ctx->save_for_backward(to_save);  // the weights: autograd checks they are not modified
    ctx->saved_data["n_lin"] = n_lin;
    ctx->saved_data["k_mode"] = k_mode;
    ctx->saved_data["k_kinds"] = k_kinds;
    ctx->saved_data["k_args"] = k_args;
    ctx->saved_data["coef"] = coef;
    ctx->saved_data["k_given_grad"] = k_mode == kGiven && k_given.value().requires_grad();
    ctx->saved_data["inputs"] = inputs;
    ctx->saved_data["factors"] = factors;
    ctx->saved_data["masks"] = masks;
    ctx->saved_data["operands"] = operands;
    ctx->saved_data["k_in"] = k_in;
    ctx->saved_data["k_saved"] = k_saved;
    ctx->saved_data["misc"] = std::vector<Tensor>{y, rows, n, inv, r, k, st, m3};
    return y * r;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    TORCH_CHECK(!torch::autograd::GradMode::is_enabled(),
                "LipsNet's fused backward is not twice differentiable; build the network with "
                "fused_backward=False for double backward (create_graph=True)");
    const auto g = grad_outputs[0];
    const auto saved = ctx->get_saved_variables();
    const int64_t n_lin = ctx->saved_data["n_lin"].toInt();
    const int64_t k_mode = ctx->saved_data["k_mode"].toInt();
    const double coef = ctx->saved_data["coef"].toDouble();
    const auto k_kinds = ctx->saved_data["k_kinds"].toIntVector();
    const auto k_args = ctx->saved_data["k_args"].toDoubleVector();
    const auto inputs = ctx->saved_data["inputs"].toTensorVector();
    const auto factors = ctx->saved_data["factors"].toTensorVector();
    const auto masks = ctx->saved_data["masks"].toTensorVector();
    const auto operands = ctx->saved_data["operands"].toTensorVector();
    const auto misc = ctx->saved_data["misc"].toTensorVector();
    const auto &y = misc[0], &rows = misc[1], &n = misc[2], &inv = misc[3], &r = misc[4],
               &k = misc[5], &st = misc[6], &m3 = misc[7];
    std::vector<Tensor> ws(saved.begin(), saved.begin() + n_lin);

    // the head: out = y * r, r = K / (n + eps)
    auto gr = at::linalg_vecdot(g, y, 1).unsqueeze(1);
    auto gk = gr * inv;
    if (gk.sizes() != k.sizes()) gk = gk.sum_to_size(k.sizes());
    if (coef != 0.0) gk = at::add(gk, k, coef);
    // d out / d n = -K y / (n + eps)^2 and d n / d J = J / n (zero where J == 0)
    auto scale = (gr * r).mul_(inv).div_(n.clamp_min(1e-30)).neg_();
    const int64_t batch = g.size(0), k_out = g.size(1);
    auto gs = (rows * scale).view({batch, k_out, -1});

    std::vector<Tensor> gw(n_lin), gb(n_lin);
    // later steps of the rows, from the input end
    for (int64_t i = 0; i < n_lin - 2; ++i) {
      const size_t at_ = static_cast<size_t>(n_lin - 3 - i);
      const auto &du = masks[at_], &s2 = operands[at_];
      auto g2 = gs.reshape({s2.size(0), -1});
      acc_mm(gw, i, s2.t(), g2);
      gs = at::mm(g2, ws[i].t()).view({batch, k_out, -1}).mul_(du);
    }
    // the folded first step
    auto gt = at::mm(factors[n_lin - 2].t(), gs.reshape({batch, -1}))
                  .view({st.size(0), k_out, m3.size(2)});
    gw[n_lin - 2] = (gt * st).sum(1);  // the later steps only touched W_0 .. W_{n-3}
    gw[n_lin - 1] = (gt * m3).sum(2).t();
    // f's own backward
    Tensor gz = g * r;
    for (int64_t i = n_lin - 1; i >= 0; --i) {
      acc_mm(gw, i, gz.t(), inputs[i]);
      gb[i] = gz.sum(0);
      if (i > 0) gz = at::mm(gz, ws[i]).mul_(factors[i - 1]);
    }

    // gradients in the order of forward's arguments (one per tensor of a list)
    variable_list out;
    out.push_back(Tensor());  // x
    for (int64_t i = 0; i < n_lin; ++i) {
      out.push_back(gw[i]);
      out.push_back(gb[i]);
    }
    out.push_back(Tensor());  // f_kinds
    out.push_back(Tensor());  // f_args
    const bool given_grad = ctx->saved_data["k_given_grad"].toBool();
    out.push_back(k_mode == kGiven && given_grad ? gk : Tensor());  // k_given
    if (k_mode == kScalar) {
      out.push_back(at::softplus_backward(gk, saved[n_lin], 1.0, 20.0));
    } else if (k_mode == kNet) {
      const auto k_in = ctx->saved_data["k_in"].toTensorVector();
      const auto k_saved = ctx->saved_data["k_saved"].toTensorVector();
      const size_t nk = k_kinds.size();
      std::vector<Tensor> kg(2 * nk);
      Tensor gzk = gk;
      for (size_t jj = nk; jj-- > 0;) {
        gzk = k_act_backward(k_kinds[jj], k_args[jj], gzk, k_saved[jj]);
        kg[2 * jj] = at::mm(gzk.t(), k_in[jj]);
        kg[2 * jj + 1] = gzk.sum(0);
        if (jj > 0) gzk = at::mm(gzk, saved[n_lin + jj]);
      }
      for (auto& t : kg) out.push_back(t);
    }
    for (int i = 0; i < 5; ++i) out.push_back(Tensor());  // k_kinds, k_args, k_mode, eps, coef
    return out;
  }
};

Tensor mgn(const Tensor& x, std::vector<Tensor> f_params, std::vector<int64_t> f_kinds,
           std::vector<double> f_args, const std::optional<Tensor>& k_given,
           std::vector<Tensor> k_params, std::vector<int64_t> k_kinds, std::vector<double> k_args,
           int64_t k_mode, double eps, double coef) {
  return LipsNetMGN::apply(x, at::TensorList(f_params), f_kinds, f_args, k_given, at::TensorList(k_params),
                    k_kinds, k_args, k_mode, eps, coef);
}

}  // namespace lipsnet

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("mgn", &lipsnet::mgn, "LipsNet's output K f / (||J_f||_F + eps) as one autograd node");
}
