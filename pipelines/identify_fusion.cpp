// Fusion of a query trial's tests into one decision (issue 17 item 3c; method.md §10, "Fusion
// over a trial"): `identify --fusion sum|vote` under a holdout that leaves whole trials out.
#include <map>
#include <stdexcept>

#include "pipelines/detail/identify_units.hpp"
#include "pipelines/identify.hpp"

namespace gaitflow {

std::vector<TrialOutcome> fuse_trials(const std::vector<TestOutcome>& tests, const std::vector<std::string>& trial_of,
                                      const std::vector<std::int32_t>& subjects, Fusion f) {
  if (trial_of.size() != tests.size()) throw std::logic_error("fuse_trials: one trial id per test needed");
  const std::size_t S = subjects.size();
  std::map<std::int32_t, std::size_t> index;
  for (std::size_t k = 0; k < S; ++k) index[subjects[k]] = k;
  std::vector<TrialOutcome> out;
  std::map<std::pair<std::int32_t, std::string>, std::size_t> at;  // (repeat, trial) -> row of out
  std::vector<std::vector<double>> sums;
  for (std::size_t i = 0; i < tests.size(); ++i) {
    const TestOutcome& t = tests[i];
    if (t.scores.size() != S)
      throw std::logic_error("fuse_trials: test " + std::to_string(i) + " has " + std::to_string(t.scores.size()) +
                             " scores, not one per subject (" + std::to_string(S) + ")");
    const auto [it, fresh] = at.emplace(std::make_pair(t.repeat, trial_of[i]), out.size());
    if (fresh) {
      TrialOutcome o;
      o.trial = trial_of[i];
      o.repeat = t.repeat;
      o.true_subject = t.true_subject;
      o.votes.assign(S, 0);
      out.push_back(std::move(o));
      sums.emplace_back(S, 0.0);
    }
    TrialOutcome& o = out[it->second];
    if (o.true_subject != t.true_subject)
      throw std::logic_error("fuse_trials: trial " + o.trial + " holds tests of subjects " +
                             std::to_string(o.true_subject) + " and " + std::to_string(t.true_subject));
    ++o.tests;
    std::vector<double>& sum = sums[it->second];
    for (std::size_t k = 0; k < S; ++k) sum[k] += t.scores[k];
    const auto p = index.find(t.predicted);
    if (p == index.end()) throw std::logic_error("fuse_trials: a test names a subject outside the gallery");
    ++o.votes[p->second];
  }
  for (std::size_t r = 0; r < out.size(); ++r) {
    TrialOutcome& o = out[r];
    const std::vector<double>& sum = sums[r];
    // Sum: the largest summed score; vote: the most votes, ties to the larger summed score;
    // remaining ties (and NaN, never expected) to the first subject.
    std::size_t best = 0;
    for (std::size_t k = 1; k < S; ++k) {
      const double a = identify_detail::comparable(sum[k]), b = identify_detail::comparable(sum[best]);
      const bool better = f == Fusion::Vote ? o.votes[k] > o.votes[best] || (o.votes[k] == o.votes[best] && a > b)
                                            : a > b;
      if (better) best = k;
    }
    o.predicted = subjects[best];
    o.scores.resize(S);
    for (std::size_t k = 0; k < S; ++k) o.scores[k] = sum[k] / static_cast<double>(o.tests);
  }
  return out;
}

namespace identify_detail {

void summarise_trials(IdentifyResult& r) {
  const std::size_t S = r.subjects.size();
  std::map<std::int32_t, std::size_t> index;
  for (std::size_t k = 0; k < S; ++k) index[r.subjects[k]] = k;
  RowMatrix counts = RowMatrix::Zero(static_cast<Eigen::Index>(S), static_cast<Eigen::Index>(S));
  std::size_t correct = 0;
  for (const TrialOutcome& t : r.trials) {
    counts(static_cast<Eigen::Index>(index.at(t.true_subject)), static_cast<Eigen::Index>(index.at(t.predicted))) += 1;
    correct += t.true_subject == t.predicted;
  }
  r.trial_confusion = counts;
  double diag = 0;
  std::size_t tested = 0;
  for (Eigen::Index i = 0; i < counts.rows(); ++i) {
    const double n = counts.row(i).sum();
    if (n > 0) {
      r.trial_confusion.row(i) *= 100.0 / n;
      ++tested;
    }
    diag += r.trial_confusion(i, i);
  }
  r.trial_accuracy = r.trials.empty() ? 0.0 : static_cast<double>(correct) / static_cast<double>(r.trials.size());
  r.trial_mean_class_accuracy = tested ? diag / 100.0 / static_cast<double>(tested) : 0.0;
}

}  // namespace identify_detail
}  // namespace gaitflow
