# Slips in the paper's equations (Sections 2.2-2.4, 3.2.1; Algorithms 1 and 2), as found
# while re-deriving the backpropagation in cpreplicate/backprop.py. Each item:
#   where: location; printed: LaTeX as printed; corrected: LaTeX corrected;
#   why: one sentence saying how to verify it.
# The code follows the corrected forms; tests/test_backprop.py checks the hand gradient
# against torch autograd (and gradcheck against finite differences).

- where: Eq. 5 (sentence after it)
  printed: |-
    \boldsymbol{W}^{[l+1]} \text{ is the matrix whose elements are } w_{ik}^{[l]}
  corrected: |-
    \boldsymbol{W}^{[l+1]} \text{ is the matrix whose elements are } w_{ik}^{[l+1]}
  why: >-
    Eq. 4 names the weights into layer l+1 w_{ik}^{[l+1]}, so the matrix W^{[l+1]} in
    Eq. 5 must hold w^{[l+1]}, not the previous layer's w^{[l]}.

- where: Eq. 6
  printed: |-
    U(\boldsymbol{\theta}) = \mathbb{E}[G_0] = \mathbb{E}[\sum_{t'=t}^T \gamma^{t'-t} r_{t'}]
  corrected: |-
    U(\boldsymbol{\theta}) = \mathbb{E}[G_0] = \mathbb{E}[\sum_{t'=0}^T \gamma^{t'} r_{t'}]
  why: >-
    G_0 is Eq. 3 at t = 0, so the sum starts at t'=0 with exponent t'; as printed the
    right-hand side depends on a free t and equals E[G_t], not E[G_0].

- where: Eq. 8
  printed: |-
    \frac{\partial U}{\partial w_{ij}^{[L]}} = \frac{\partial U}{\partial a_i^{[L]}} \frac{a_i^{[L]}}{\partial w_{ij}^{[L]}}
  corrected: |-
    \frac{\partial U}{\partial w_{ij}^{[L]}} = \frac{\partial U}{\partial a_i^{[L]}} \frac{\partial a_i^{[L]}}{\partial w_{ij}^{[L]}}
  why: >-
    The second factor is a partial derivative (as Eq. 9 then evaluates it), so its
    numerator is missing the \partial.

- where: Eqs. 8-13 and Algorithm 1 (delta^[L] line), with the softmax output of Sec. 3.2.2
  printed: |-
    \frac{\partial U}{\partial w_{ij}^{[L]}} = \frac{\partial U}{\partial a_i^{[L]}} \sigma_L'(z_i^{[L]}) a_j^{[L-1]},
    \quad \boldsymbol{\delta}^{[L]} = \nabla_{\boldsymbol{a}^{[L]}} U \odot \sigma_L'(\boldsymbol{z}^{[L]})
  corrected: |-
    \frac{\partial U}{\partial w_{ij}^{[L]}} = \sum_{k=1}^{m^{[L]}} \frac{\partial U}{\partial a_k^{[L]}} \frac{\partial a_k^{[L]}}{\partial z_i^{[L]}} a_j^{[L-1]},
    \quad \frac{\partial a_k^{[L]}}{\partial z_i^{[L]}} = a_k^{[L]}(\delta_{ki} - a_i^{[L]}),
    \quad \boldsymbol{\delta}^{[L]} = \boldsymbol{J}_{\sigma_L}(\boldsymbol{z}^{[L]})^T \nabla_{\boldsymbol{a}^{[L]}} U
    \;(= G_t(\boldsymbol{e}_{a_t} - \boldsymbol{a}^{[L]}) \text{ for } U_t = G_t \log a_{a_t}^{[L]})
  why: >-
    Eqs. 8-13 assume a_i^{[L]} depends only on z_i^{[L]} (element-wise activation), but the
    paper's output activation is softmax, whose Jacobian diag(a) - a a^T is not diagonal, so
    the single-term chain rule drops the k != i terms.

- where: Eq. 19
  printed: |-
    \nabla_{\boldsymbol{W}^{[l]}} U = \sigma'_{l}(\boldsymbol{z}^{[l]}) \odot [\boldsymbol{W}^{[l+1]T} (\nabla_{\boldsymbol{a}^{[l+1]}} U \odot \sigma'_{l+1}(\boldsymbol{z}^{[l+1]})] \boldsymbol{a}^{[l-1]T}
  corrected: |-
    \nabla_{\boldsymbol{W}^{[l]}} U = \left(\sigma'_{l}(\boldsymbol{z}^{[l]}) \odot [\boldsymbol{W}^{[l+1]T} (\nabla_{\boldsymbol{a}^{[l+1]}} U \odot \sigma'_{l+1}(\boldsymbol{z}^{[l+1]}))]\right) \boldsymbol{a}^{[l-1]T}
  why: >-
    The parenthesis opened before \nabla_{a^{[l+1]}}U is never closed, and since the
    Hadamard product is defined between the two m^{[l]}-vectors only, the outer product with
    a^{[l-1]T} must come last (Eq. 17: a_j^{[l-1]} times the i-th entry of that vector).

- where: Definitions before Eq. 19 (\nabla_{b^{[l]}} U)
  printed: |-
    \nabla_{\boldsymbol{b}^{[l]}} U \text{ be a vector with elements } \frac{\partial U}{\partial a_k^{[l]}}
  corrected: |-
    \nabla_{\boldsymbol{b}^{[l]}} U \text{ be a vector with elements } \frac{\partial U}{\partial b_k^{[l]}}
  why: >-
    As printed the bias gradient is defined identically to \nabla_{a^{[l]}}U in the next
    clause; Eq. 18, which it vectorises, is the derivative with respect to b_i^{[l]}.

- where: Eq. 20
  printed: |-
    \nabla_{\boldsymbol{b}^{[l]}} U = \sigma_l'(\boldsymbol{z}^{[l]}) \odot [\boldsymbol{W}^{[l]T} (\nabla_{\boldsymbol{a}^{[l+1]}} U \odot \sigma_{l+1}'(\boldsymbol{z}^{[l+1]})]
  corrected: |-
    \nabla_{\boldsymbol{b}^{[l]}} U = \sigma_l'(\boldsymbol{z}^{[l]}) \odot [\boldsymbol{W}^{[l+1]T} (\nabla_{\boldsymbol{a}^{[l+1]}} U \odot \sigma_{l+1}'(\boldsymbol{z}^{[l+1]}))]
  why: >-
    Eqs. 15 and 18 sum w_{ki}^{[l+1]} over k, i.e. multiply by W^{[l+1]T} (W^{[l]T} does not
    even have m^{[l+1]} columns), and the parenthesis before \nabla is never closed.

- where: Algorithm 1 (forward loop)
  printed: |-
    \boldsymbol{z}^{[l]} = \boldsymbol{w}^{[l]} \boldsymbol{a}^{[l-1]} + \boldsymbol{b}^{[l]}
  corrected: |-
    \boldsymbol{z}^{[l]} = \boldsymbol{W}^{[l]} \boldsymbol{a}^{[l-1]} + \boldsymbol{b}^{[l]}
  why: >-
    The weight matrix is W^{[l]} (Eq. 5); lower-case w is used elsewhere only for its scalar
    elements w_{ij}^{[l]}.

- where: Algorithm 1 (delta^[L] line)
  printed: |-
    \boldsymbol{\delta}^{[L]} = \nabla_{\boldsymbol{a}^{[L]}} U \odot \sigma_{L'}(z_i^{[L]})
  corrected: |-
    \boldsymbol{\delta}^{[L]} = \nabla_{\boldsymbol{a}^{[L]}} U \odot \sigma_L'(\boldsymbol{z}^{[L]})
  why: >-
    This is a vector equation, so the argument is the vector z^{[L]} rather than its
    i-th component, and the prime belongs on \sigma_L as in Eqs. 19-20 (for the softmax
    output see the Eqs. 8-13 item).

- where: Algorithm 1 (delta^[l] line)
  printed: |-
    \boldsymbol{\delta}^{[l]} = \sigma_{l'}(\boldsymbol{z}^{[l]}) \odot (\boldsymbol{W}^{[l]^T} \boldsymbol{\delta}^{[l+1]})
  corrected: |-
    \boldsymbol{\delta}^{[l]} = \sigma_l'(\boldsymbol{z}^{[l]}) \odot (\boldsymbol{W}^{[l+1]^T} \boldsymbol{\delta}^{[l+1]})
  why: >-
    Same slip as Eq. 20: delta^{[l+1]} has m^{[l+1]} entries and is propagated back through
    the weights of layer l+1 (Eq. 15), so the matrix is W^{[l+1]T}.

- where: Algorithm 1 (backward loop range)
  printed: |-
    \textbf{for } l = L-1, L-2, \dots, 2: \ \boldsymbol{\delta}^{[l]} = \dots;\ \nabla_{\boldsymbol{W}^{[l]}} U = \boldsymbol{\delta}^{[l]} \boldsymbol{a}^{[l-1]T},\ \nabla_{\boldsymbol{b}^{[l]}} U = \boldsymbol{\delta}^{[l]}
  corrected: |-
    \nabla_{\boldsymbol{W}^{[L]}} U = \boldsymbol{\delta}^{[L]} \boldsymbol{a}^{[L-1]T},\ \nabla_{\boldsymbol{b}^{[L]}} U = \boldsymbol{\delta}^{[L]};
    \ \textbf{for } l = L-1, \dots, 2: \ \boldsymbol{\delta}^{[l]} = \dots;\ \nabla_{\boldsymbol{W}^{[l]}} U = \boldsymbol{\delta}^{[l]} \boldsymbol{a}^{[l-1]T},\ \nabla_{\boldsymbol{b}^{[l]}} U = \boldsymbol{\delta}^{[l]}
  why: >-
    With the gradient step inside a loop that starts at L-1, the output layer's gradients
    (Eqs. 10 and 13) are never computed although the algorithm claims to output all of
    \nabla_\theta U.

- where: Eq. 23 (and Algorithm 2's gradient line)
  printed: |-
    \nabla_{\boldsymbol{\theta}} U(\boldsymbol{\theta}) = \sum_{t=0}^{T} \nabla_{\boldsymbol{\theta}} \log[\pi(a_t|s_t, \boldsymbol{\theta})] G_t
  corrected: |-
    \nabla_{\boldsymbol{\theta}} U(\boldsymbol{\theta}) = \mathbb{E}_{\tau}\Big[\sum_{t=0}^{T} \gamma^{t} \nabla_{\boldsymbol{\theta}} \log[\pi(a_t|s_t, \boldsymbol{\theta})] G_t\Big]
  why: >-
    The printed sum is a one-trajectory sample, not the gradient itself (U is an expectation,
    Eq. 6), and for gamma < 1 the policy-gradient theorem for U = E[G_0] carries a gamma^t
    weight (Sutton and Barto 2018, Sec. 13.3); the printed, gamma^t-free estimator is what
    REINFORCE implementations, and this replication, actually use.

- where: Algorithm 2 (trajectory)
  printed: |-
    \tau = (s_0, a_0, r_0, s_1, a_1, r_2, \dots, s_T, a_T, r_T)
  corrected: |-
    \tau = (s_0, a_0, r_0, s_1, a_1, r_1, \dots, s_T, a_T, r_T)
  why: >-
    The reward following (s_1, a_1) is r_1, as in the trajectory defined in Section 2.1.

- where: Algorithm 2 (return)
  printed: |-
    G_t \leftarrow \sum_{i=t}^T \gamma^{i-t} r_t
  corrected: |-
    G_t \leftarrow \sum_{i=t}^T \gamma^{i-t} r_i
  why: >-
    The summand must use the summation index (Eq. 3 sums r_{t'}); with r_t it would give
    r_t times a geometric series instead of the discounted return.
