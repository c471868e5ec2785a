#include "pipelines/ingest.hpp"
