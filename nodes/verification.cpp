// Open-set identification maths: score normalisation, ROC/DET, EER, threshold at a FAR, CMC.
#include "nodes/verification.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "engine/errors.hpp"

namespace gaitflow {

const char* score_norm_name(ScoreNorm n) { return name_of(kScoreNormNames, n); }
ScoreNorm parse_score_norm(const std::string& s) { return parse_enum(kScoreNormNames, s, "--norm"); }

namespace {
double finite_or_lowest(double v) { return std::isfinite(v) ? v : std::numeric_limits<double>::lowest(); }

/// The mean of every score but the best one's (index b), non-finite scores as the lowest double:
/// the cohort of the other models (T-norm, cohort normalisation). Needs at least 2 scores.
double mean_of_others(const std::vector<double>& scores, std::size_t b) {
  double mean = 0;
  for (std::size_t k = 0; k < scores.size(); ++k)
    if (k != b) mean += finite_or_lowest(scores[k]);
  return mean / static_cast<double>(scores.size() - 1);
}
}  // namespace

NormalisedScore normalise_scores(const std::vector<double>& scores, ScoreNorm norm, int frames,
                                 const CohortStats* cohort) {
  return normalise_scores(scores, norm, frames, cohort, std::numeric_limits<double>::quiet_NaN());
}

NormalisedScore normalise_scores(const std::vector<double>& scores, ScoreNorm norm, int frames,
                                 const CohortStats* cohort, double world) {
  NormalisedScore out;
  const std::size_t S = scores.size();
  if (S == 0) return out;
  if ((norm == ScoreNorm::ZNorm || norm == ScoreNorm::GNorm) && (!cohort || cohort->mean.size() != S || cohort->sd.size() != S))
    throw std::invalid_argument("znorm: cohort statistics missing or of the wrong size");
  // Every normalisation names the model of the best raw score (ties: the first).
  std::size_t b = 0;
  for (std::size_t k = 1; k < S; ++k)
    if (finite_or_lowest(scores[k]) > finite_or_lowest(scores[b])) b = k;
  out.best = static_cast<int>(b);
  const double top = finite_or_lowest(scores[b]);
  switch (norm) {
    case ScoreNorm::Raw: out.statistic = top; break;
    case ScoreNorm::Frame: out.statistic = top / std::max(frames, 1); break;
    case ScoreNorm::Margin: {
      double second = std::numeric_limits<double>::lowest();
      bool any = false;
      for (std::size_t k = 0; k < S; ++k)
        if (k != b && (!any || finite_or_lowest(scores[k]) > second)) {
          second = finite_or_lowest(scores[k]);
          any = true;
        }
      out.statistic = any ? top - second : 0.0;
      break;
    }
    case ScoreNorm::TNorm: {
      if (S < 2) {
        out.statistic = 0;
        break;
      }
      const double mean = mean_of_others(scores, b);
      double var = 0;
      for (std::size_t k = 0; k < S; ++k)
        if (k != b) var += (finite_or_lowest(scores[k]) - mean) * (finite_or_lowest(scores[k]) - mean);
      const double sd = std::sqrt(var / static_cast<double>(S - 1));
      out.statistic = (top - mean) / std::max(sd, 1e-12);
      break;
    }
    case ScoreNorm::ZNorm:
    case ScoreNorm::GNorm:
      out.statistic = (top - cohort->mean[b]) / std::max(cohort->sd[b], 1e-12);
      break;
    case ScoreNorm::World:
      if (!std::isfinite(world)) throw std::invalid_argument("world: the query's world-model score is missing");
      out.statistic = top - world;
      break;
    case ScoreNorm::Cohort: {
      if (S < 2) {
        out.statistic = 0;
        break;
      }
      out.statistic = top - mean_of_others(scores, b);
      break;
    }
  }
  return out;
}

int rank_of(const std::vector<double>& scores, std::size_t truth) {
  if (truth >= scores.size()) throw std::invalid_argument("rank_of: index out of range");
  const double t = finite_or_lowest(scores[truth]);
  int rank = 1;
  for (std::size_t k = 0; k < scores.size(); ++k)
    if (k != truth && finite_or_lowest(scores[k]) >= t) ++rank;
  return rank;
}

double fraction_at_least(const std::vector<double>& values, double threshold) {
  if (values.empty()) return 0;
  std::size_t n = 0;
  for (double v : values) n += v >= threshold;
  return static_cast<double>(n) / static_cast<double>(values.size());
}

Roc roc_curve(const std::vector<double>& genuine, const std::vector<double>& impostor) {
  if (genuine.empty() || impostor.empty())
    throw std::invalid_argument("ROC: needs genuine and impostor scores (got " + std::to_string(genuine.size()) +
                                " and " + std::to_string(impostor.size()) + ")");
  std::vector<double> g = genuine, im = impostor, all;
  std::sort(g.begin(), g.end());
  std::sort(im.begin(), im.end());
  all.reserve(g.size() + im.size());
  std::merge(g.begin(), g.end(), im.begin(), im.end(), std::back_inserter(all));
  all.erase(std::unique(all.begin(), all.end()), all.end());
  Roc r;
  const auto ng = static_cast<double>(g.size()), ni = static_cast<double>(im.size());
  for (double t : all) {
    // accepted: >= t; FRR = genuine below t, FAR = impostors at or above t
    const auto below_g = static_cast<double>(std::lower_bound(g.begin(), g.end(), t) - g.begin());
    const auto below_i = static_cast<double>(std::lower_bound(im.begin(), im.end(), t) - im.begin());
    r.threshold.push_back(t);
    r.frr.push_back(below_g / ng);
    r.far.push_back((ni - below_i) / ni);
  }
  // Past the largest statistic nothing is accepted.
  r.threshold.push_back(std::nextafter(all.back(), std::numeric_limits<double>::infinity()));
  r.frr.push_back(1.0);
  r.far.push_back(0.0);
  for (std::size_t i = 0; i < r.threshold.size(); ++i) {
    if (r.far[i] > r.frr[i]) continue;
    r.eer_threshold = r.threshold[i];
    if (i == 0) {
      r.eer = (r.far[0] + r.frr[0]) / 2;
    } else {
      // FAR - FRR goes from positive (i-1) to <= 0 (i): the crossing of the two segments
      const double a = r.far[i - 1] - r.frr[i - 1], b = r.far[i] - r.frr[i];
      const double f = a / (a - b);
      r.eer = r.far[i - 1] + f * (r.far[i] - r.far[i - 1]);
    }
    break;
  }
  return r;
}

double threshold_at_far(const std::vector<double>& impostor, double far) {
  if (impostor.empty()) throw std::invalid_argument("threshold_at_far: no impostor scores");
  if (!(far >= 0 && far <= 1)) throw UsageError("--far must be between 0 and 1 (got " + std::to_string(far) + ")");
  std::vector<double> im = impostor;
  std::sort(im.begin(), im.end(), std::greater<>());
  // k impostors may be accepted: the threshold lies above the (k+1)-th largest
  const auto k = static_cast<std::size_t>(std::floor(far * static_cast<double>(im.size()) + 1e-9));
  if (k >= im.size()) return im.back();
  const double above = im[k];
  if (k == 0) return std::nextafter(above, std::numeric_limits<double>::infinity()) + std::abs(above) * 1e-9;
  const double next = im[k - 1];  // the smallest accepted one
  return next > above ? (above + next) / 2 : std::nextafter(above, std::numeric_limits<double>::infinity());
}

const char* window_stat_name(WindowStat w) { return name_of(kWindowStatNames, w); }

NormalisedScore window_statistic(const std::vector<double>& m, std::size_t S, WindowStat stat,
                                 std::vector<double>* mean_out) {
  if (S == 0 || m.empty() || m.size() % S != 0)
    throw std::invalid_argument("window_statistic: " + std::to_string(m.size()) + " scores are not W x " +
                                std::to_string(S) + " windows");
  const std::size_t W = m.size() / S;
  std::vector<double> mean(S, 0.0), votes(S, 0.0);
  std::vector<char> in(S, 0);
  for (std::size_t w = 0; w < W; ++w) {
    const double* row = m.data() + w * S;
    std::size_t best = S;
    for (std::size_t k = 0; k < S; ++k) {
      if (std::isnan(row[k])) continue;
      in[k] = 1;
      mean[k] += finite_or_lowest(row[k]) / static_cast<double>(W);
      if (best == S || finite_or_lowest(row[k]) > finite_or_lowest(row[best])) best = k;
    }
    if (best < S) votes[best] += 1;
  }
  for (std::size_t k = 0; k < S; ++k)
    if (!in[k]) mean[k] = std::numeric_limits<double>::lowest();
  // The model of the largest mean (ties: the first); for Vote, of the most votes (ties: the larger mean).
  std::size_t b = 0;
  for (std::size_t k = 1; k < S; ++k) {
    const bool better = stat == WindowStat::Vote
                            ? votes[k] > votes[b] || (votes[k] == votes[b] && mean[k] > mean[b])
                            : mean[k] > mean[b];
    if (in[k] && (!in[b] || better)) b = k;
  }
  NormalisedScore out;
  out.best = in[b] ? static_cast<int>(b) : -1;
  if (out.best < 0) return out;
  switch (stat) {
    case WindowStat::Mean: out.statistic = mean[b]; break;
    case WindowStat::Vote: out.statistic = votes[b] / static_cast<double>(W); break;
    case WindowStat::Median: {
      std::vector<double> col(W);
      for (std::size_t w = 0; w < W; ++w) col[w] = finite_or_lowest(m[w * S + b]);
      std::sort(col.begin(), col.end());
      out.statistic = W % 2 ? col[W / 2] : (col[W / 2 - 1] + col[W / 2]) / 2;
      break;
    }
  }
  if (mean_out) *mean_out = std::move(mean);
  return out;
}

NestedRates nested_rates(const std::vector<double>& genuine, const std::vector<int>& genuine_subject,
                         const std::vector<char>& genuine_correct, const std::vector<double>& impostor,
                         const std::vector<int>& impostor_subject, double far) {
  if (genuine.size() != genuine_subject.size() || genuine.size() != genuine_correct.size() ||
      impostor.size() != impostor_subject.size())
    throw std::invalid_argument("nested_rates: statistics and labels differ in length");
  NestedRates r;
  if (genuine.empty() || impostor.empty()) return r;
  std::vector<int> subjects(genuine_subject);
  subjects.insert(subjects.end(), impostor_subject.begin(), impostor_subject.end());
  std::sort(subjects.begin(), subjects.end());
  subjects.erase(std::unique(subjects.begin(), subjects.end()), subjects.end());
  std::size_t named = 0, rejected = 0;
  for (int s : subjects) {
    std::vector<double> g, im;  // the other subjects' queries: what calibrates s's threshold
    for (std::size_t i = 0; i < genuine.size(); ++i)
      if (genuine_subject[i] != s) g.push_back(genuine[i]);
    for (std::size_t i = 0; i < impostor.size(); ++i)
      if (impostor_subject[i] != s) im.push_back(impostor[i]);
    if (g.empty() || im.empty()) return r;
    const double t = far < 0 ? roc_curve(g, im).eer_threshold : threshold_at_far(im, far);
    for (std::size_t i = 0; i < genuine.size(); ++i)
      if (genuine_subject[i] == s) named += genuine[i] >= t && genuine_correct[i];
    for (std::size_t i = 0; i < impostor.size(); ++i)
      if (impostor_subject[i] == s) rejected += impostor[i] < t;
  }
  r.genuine_named = static_cast<double>(named) / static_cast<double>(genuine.size());
  r.impostor_rejected = static_cast<double>(rejected) / static_cast<double>(impostor.size());
  r.valid = true;
  return r;
}

std::vector<double> cmc_curve(const std::vector<int>& ranks, int max_rank) {
  std::vector<double> c(static_cast<std::size_t>(std::max(max_rank, 0)), 0.0);
  if (ranks.empty()) return c;
  for (int r = 1; r <= max_rank; ++r) {
    std::size_t n = 0;
    for (int x : ranks) n += x <= r;
    c[static_cast<std::size_t>(r - 1)] = static_cast<double>(n) / static_cast<double>(ranks.size());
  }
  return c;
}

}  // namespace gaitflow
