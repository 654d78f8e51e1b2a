#include "sonospine/stream/igtl_client.hpp"
#include "sonospine/stream/igtl_once.hpp"

#include <Eigen/Geometry>
#include <fcntl.h>
#include <igtlImageMessage.h>
#include <igtlMessageHeader.h>
#include <igtlTransformMessage.h>
#include <igtl_header.h>
#include <igtl_image.h>
#include <igtl_transform.h>
#include <igtl_util.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

namespace sonospine::stream {

const char* linkStateName(IgtlLinkState s) {
  switch (s) {
    case IgtlLinkState::Connecting: return "connecting";
    case IgtlLinkState::Connected: return "connected";
    case IgtlLinkState::Lost: return "lost";
    case IgtlLinkState::Stopped: return "stopped";
  }
  return "?";
}

namespace {

constexpr int kPollSliceMs = 100;  // how often a blocked read looks at the stop flag

std::uint64_t bigEndian64(const unsigned char* p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v = (v << 8) | p[i];
  return v;
}

/// A fixed-size, NUL-padded text field of the header.
std::string headerText(const unsigned char* p, std::size_t n) {
  const auto* c = reinterpret_cast<const char*>(p);
  return std::string(c, strnlen(c, n));
}

Eigen::Matrix4d toEigen(const igtl::Matrix4x4& m) {
  Eigen::Matrix4d e;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) e(r, c) = m[r][c];
  return e;
}

double timeStampOf(igtl::MessageBase* msg) {
  igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
  msg->GetTimeStamp(ts);
  return ts->GetTimeStamp();
}

bool finite(const Eigen::Matrix4d& m) { return m.allFinite(); }

}  // namespace

IgtlClient::IgtlClient(IgtlClientConfig cfg) : cfg_(std::move(cfg)) {
  if (cfg_.host.empty()) throw std::invalid_argument("igtl client: no host");
  if (cfg_.port < 1 || cfg_.port > 65535) throw std::invalid_argument("igtl client: port " + std::to_string(cfg_.port) + " out of 1..65535");
  if (cfg_.probe_history == 0) throw std::invalid_argument("igtl client: the probe history needs room for one transform");
}

IgtlClient::~IgtlClient() { stop(); }

void IgtlClient::start() {
  if (running_.exchange(true)) return;
  detail::initialiseIgtlOnce();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    state_ = IgtlLinkState::Connecting;
  }
  thread_ = std::thread([this] { loop(); });
}

void IgtlClient::stop() {
  if (!running_.exchange(false)) return;
  if (thread_.joinable()) thread_.join();
  closeSocket();
  std::lock_guard<std::mutex> lock(mutex_);
  state_ = IgtlLinkState::Stopped;
  changed_.notify_all();
}

IgtlLinkState IgtlClient::state() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return state_;
}

IgtlClientCounters IgtlClient::counters() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

std::string IgtlClient::lastError() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return last_error_;
}

std::optional<ReceivedTransform> IgtlClient::latestTransform(const std::string& device) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = latest_transforms_.find(device);
  if (it == latest_transforms_.end()) return std::nullopt;
  return it->second;
}

bool IgtlClient::waitConnected(double timeout_s) const {
  std::unique_lock<std::mutex> lock(mutex_);
  return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
    return state_ == IgtlLinkState::Connected || state_ == IgtlLinkState::Lost || state_ == IgtlLinkState::Stopped;
  }) && state_ == IgtlLinkState::Connected;
}

std::optional<ReceivedFrame> IgtlClient::takeFrame() {
  std::lock_guard<std::mutex> lock(mutex_);
  return takeFrameLocked(Clock::now());
}

std::optional<ReceivedFrame> IgtlClient::waitFrame(double timeout_s) {
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(timeout_s));
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    const auto now = Clock::now();
    if (auto f = takeFrameLocked(now)) return f;
    if (now >= deadline) return std::nullopt;
    // Woken by every accepted message; the pose wait is in wall time, so look again every few ms.
    changed_.wait_until(lock, std::min(deadline, now + std::chrono::milliseconds(5)));
  }
}

std::optional<ReceivedFrame> IgtlClient::takeFrameLocked(Clock::time_point now) {
  if (!newest_ || newest_->frame.index <= taken_index_) return std::nullopt;
  const ReceivedFrame& f = newest_->frame;
  // Senders send the IMAGE before its TRANSFORM: give the pose a moment to arrive.
  const bool pose_after = !probe_history_.empty() && probe_history_.back().t_s >= f.t_s;
  const bool waited = now - newest_->arrival >= std::chrono::duration<double>(cfg_.pose_wait_s);
  if (!pose_after && !waited) return std::nullopt;
  ReceivedFrame out = f;
  setPose(out);
  taken_index_ = out.index;
  ++counters_.taken;
  return out;
}

void IgtlClient::setPose(ReceivedFrame& f) const {
  const ReceivedTransform* best = nullptr;
  for (const ReceivedTransform& t : probe_history_) {
    if (!best || std::abs(t.t_s - f.t_s) < std::abs(best->t_s - f.t_s)) best = &t;
  }
  if (best && std::abs(best->t_s - f.t_s) <= cfg_.max_pose_offset_s) {
    f.probe_to_reference = best->matrix;
    f.pose_source = PoseSource::Transform;
    f.pose_offset_s = best->t_s - f.t_s;
  } else {
    f.probe_to_reference =
        probeToReferenceFromImage(f.image_to_reference, f.width, f.height, f.spacing_x_mm, f.spacing_y_mm, 0.5 * f.width);
    f.pose_source = PoseSource::ImageMatrix;
    f.pose_offset_s = 0.0;
  }
}

// ---- receiver thread ---------------------------------------------------------

void IgtlClient::setError(const std::string& why) {
  std::lock_guard<std::mutex> lock(mutex_);
  last_error_ = why;
}

void IgtlClient::countBad(const std::string& why) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.bad;
  last_error_ = why;
}

void IgtlClient::countRejected(const std::string& why) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.rejected;
  last_error_ = why;
}

void IgtlClient::closeSocket() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

bool IgtlClient::connectOnce() {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const std::string where = cfg_.host + ":" + std::to_string(cfg_.port);
  if (const int e = ::getaddrinfo(cfg_.host.c_str(), std::to_string(cfg_.port).c_str(), &hints, &found); e != 0) {
    setError("OpenIGTLink " + where + ": " + ::gai_strerror(e));
    return false;
  }
  std::string why = "no address";
  for (addrinfo* a = found; a && fd_ < 0 && running_; a = a->ai_next) {
    const int fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) continue;
    ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK);  // connect with a timeout, reads with poll
    int err = ::connect(fd, a->ai_addr, a->ai_addrlen) == 0 ? 0 : errno;
    if (err == EINPROGRESS) {
      pollfd p{fd, POLLOUT, 0};
      const int n = ::poll(&p, 1, static_cast<int>(cfg_.connect_timeout_s * 1e3));
      socklen_t len = sizeof err;
      if (n <= 0) err = ETIMEDOUT;
      else ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len);
    }
    if (err == 0) {
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
      fd_ = fd;
    } else {
      why = std::strerror(err);
      ::close(fd);
    }
  }
  ::freeaddrinfo(found);
  if (fd_ < 0) {
    setError("OpenIGTLink " + where + ": cannot connect (" + why + ")");
    return false;
  }
  return true;
}

IgtlClient::Read IgtlClient::readFully(void* data, std::size_t n) {
  auto* p = static_cast<unsigned char*>(data);
  while (n > 0) {
    if (!running_) return Read::Stopped;
    const ssize_t got = ::recv(fd_, p, n, 0);
    if (got > 0) {
      p += got;
      n -= static_cast<std::size_t>(got);
      continue;
    }
    if (got == 0) return Read::Closed;
    if (errno == EINTR) continue;
    if (errno != EAGAIN && errno != EWOULDBLOCK) return Read::Closed;
    pollfd pf{fd_, POLLIN, 0};
    ::poll(&pf, 1, kPollSliceMs);
  }
  return Read::Ok;
}

IgtlClient::Read IgtlClient::skipBytes(std::size_t n) {
  unsigned char buf[4096];
  while (n > 0) {
    const std::size_t k = std::min(n, sizeof buf);
    if (const Read r = readFully(buf, k); r != Read::Ok) return r;
    n -= k;
  }
  return Read::Ok;
}

void IgtlClient::loop() {
  bool ever_connected = false;
  while (running_) {
    if (fd_ < 0) {
      if (!connectOnce()) {
        if (!cfg_.reconnect && ever_connected) break;
        for (double waited = 0; running_ && waited < cfg_.reconnect_interval_s; waited += 0.05)
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        continue;
      }
      ever_connected = true;
      std::lock_guard<std::mutex> lock(mutex_);
      ++counters_.connections;
      state_ = IgtlLinkState::Connected;
      changed_.notify_all();
    }
    if (handleMessage()) continue;
    closeSocket();
    if (!running_) break;
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.disconnects;
    state_ = cfg_.reconnect ? IgtlLinkState::Connecting : IgtlLinkState::Lost;
    changed_.notify_all();
    if (!cfg_.reconnect) break;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (state_ != IgtlLinkState::Lost) state_ = running_ ? IgtlLinkState::Lost : IgtlLinkState::Stopped;
  changed_.notify_all();
}

namespace {

void putBigEndian64(unsigned char* p, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<unsigned char>(v >> (56 - 8 * i));
}

/// OpenIGTLink 3 (header version 2): the body is an extended header, the
/// content and the meta data, all under the header's CRC. Checks the CRC and
/// leaves the content with a version-1 header (its size and CRC), which
/// OpenIGTLink 1.11 unpacks; an empty string when fine, else what is wrong.
std::string unwrapVersion2(unsigned char* header, std::vector<unsigned char>& body) {
  if (crc64(body.data(), body.size(), 0) != bigEndian64(header + 50)) return "failed its CRC check";
  if (body.size() < 12) return "has no room for its extended header";
  const std::size_t ext = (std::size_t{body[0]} << 8) | body[1];
  const std::size_t meta_header = (std::size_t{body[2]} << 8) | body[3];
  const std::size_t meta = (std::size_t{body[4]} << 24) | (std::size_t{body[5]} << 16) | (std::size_t{body[6]} << 8) | body[7];
  if (ext < 12 || ext + meta_header + meta > body.size()) return "has an extended header or meta data larger than its body";
  body = std::vector<unsigned char>(body.begin() + static_cast<std::ptrdiff_t>(ext),
                                    body.end() - static_cast<std::ptrdiff_t>(meta_header + meta));
  header[0] = 0;
  header[1] = IGTL_HEADER_VERSION;
  putBigEndian64(header + 42, body.size());
  putBigEndian64(header + 50, crc64(body.data(), body.size(), 0));
  return "";
}

/// The message's body from `body`, unpacked with the CRC check; false when the check fails.
bool unpackChecked(igtl::MessageBase* msg, igtl::MessageHeader* header, const std::vector<unsigned char>& body) {
  msg->SetMessageHeader(header);
  msg->AllocatePack();
  if (!body.empty()) std::memcpy(msg->GetPackBodyPointer(), body.data(), body.size());
  return (msg->Unpack(1) & igtl::MessageHeader::UNPACK_BODY) != 0;
}

}  // namespace

bool IgtlClient::handleMessage() {
  const std::string where = cfg_.host + ":" + std::to_string(cfg_.port);
  igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
  header->InitPack();
  auto* raw = static_cast<unsigned char*>(header->GetPackPointer());
  if (const Read r = readFully(raw, IGTL_HEADER_SIZE); r != Read::Ok) {
    if (r == Read::Closed) setError("OpenIGTLink " + where + ": connection closed by the server");
    return false;
  }
  // The fields as on the wire (big-endian): version, type, device, time stamp, body size, CRC.
  const unsigned version = (static_cast<unsigned>(raw[0]) << 8) | raw[1];
  const std::string type = headerText(raw + 2, IGTL_HEADER_TYPE_SIZE);
  const std::string device = headerText(raw + 14, IGTL_HEADER_NAME_SIZE);
  const std::uint64_t body_size = bigEndian64(raw + 42);
  const std::string what = "OpenIGTLink: " + type + " '" + device + "'";
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.messages;
  }
  if (body_size > cfg_.max_body_bytes) {
    countBad(what + " from " + where + " announces a body of " + std::to_string(body_size) + " bytes (limit " +
             std::to_string(cfg_.max_body_bytes) + "); the stream cannot be trusted, reconnecting");
    return false;
  }
  const bool image = type == "IMAGE" && device == cfg_.image_device;
  const bool transform = type == "TRANSFORM";
  if (!image && !transform) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++counters_.skipped;
    }
    return skipBytes(body_size) == Read::Ok;
  }
  std::vector<unsigned char> body(body_size);
  if (readFully(body.data(), body.size()) != Read::Ok) {
    countBad(what + " cut short (connection closed mid-message)");
    return false;
  }
  if (version == 2) {
    if (const std::string why = unwrapVersion2(raw, body); !why.empty()) {
      countBad(what + " (header version 2) " + why);
      return true;
    }
  } else if (version != IGTL_HEADER_VERSION) {
    countRejected(what + " has header version " + std::to_string(version) + " (versions 1 and 2 are read)");
    return true;
  }
  header->Unpack();

  if (transform) {
    if (body.size() != IGTL_TRANSFORM_SIZE) {
      countBad(what + " body of " + std::to_string(body.size()) + " bytes (expected 48)");
      return true;
    }
    igtl::TransformMessage::Pointer msg = igtl::TransformMessage::New();
    if (!unpackChecked(msg, header, body)) {
      countBad(what + " failed its CRC check");
      return true;
    }
    igtl::Matrix4x4 m;
    msg->GetMatrix(m);
    const ReceivedTransform t{timeStampOf(msg), toEigen(m)};
    if (!finite(t.matrix) || !std::isfinite(t.t_s)) {
      countBad(what + " has non-finite values");
      return true;
    }
    acceptTransform(device, t);
    return true;
  }

  if (body.size() < IGTL_IMAGE_HEADER_SIZE) {
    countBad(what + " body of " + std::to_string(body.size()) + " bytes, shorter than its own header");
    return true;
  }
  igtl::ImageMessage::Pointer msg = igtl::ImageMessage::New();
  if (!unpackChecked(msg, header, body)) {
    countBad(what + " failed its CRC check");
    return true;
  }
  int dims[3], sub[3], off[3];
  msg->GetDimensions(dims);
  msg->GetSubVolume(sub, off);
  const int scalar = msg->GetScalarType(), components = msg->GetNumComponents();
  const std::uint64_t scalar_bytes = igtl_get_scalar_size(scalar);
  const std::uint64_t pixel_bytes = std::uint64_t(sub[0]) * std::uint64_t(sub[1]) * std::uint64_t(sub[2]) *
                                    std::uint64_t(std::max(components, 0)) * scalar_bytes;
  if (body.size() < IGTL_IMAGE_HEADER_SIZE + pixel_bytes) {
    countBad(what + " body of " + std::to_string(body.size()) + " bytes is too short for its " + std::to_string(sub[0]) + " x " +
             std::to_string(sub[1]) + " x " + std::to_string(sub[2]) + " pixels");
    return true;
  }
  if (scalar != igtl::ImageMessage::TYPE_UINT8 || components != 1) {
    countRejected(what + " has scalar type " + std::to_string(scalar) + " with " + std::to_string(components) +
                  " component(s); only uint8 grey frames (type 3, 1 component) are used");
    return true;
  }
  if (dims[2] != 1 || dims[0] < 1 || dims[1] < 1 || sub[0] != dims[0] || sub[1] != dims[1] || sub[2] != dims[2]) {
    countRejected(what + " is " + std::to_string(dims[0]) + " x " + std::to_string(dims[1]) + " x " + std::to_string(dims[2]) +
                  " (sub-volume " + std::to_string(sub[0]) + " x " + std::to_string(sub[1]) + " x " + std::to_string(sub[2]) +
                  "); only whole 2D frames are used");
    return true;
  }
  float spacing[3];
  msg->GetSpacing(spacing);
  igtl::Matrix4x4 m;
  msg->GetMatrix(m);
  ReceivedFrame f;
  f.device = device;
  f.t_s = timeStampOf(msg);
  f.width = dims[0];
  f.height = dims[1];
  f.spacing_x_mm = spacing[0];
  f.spacing_y_mm = spacing[1];
  f.image_to_reference = toEigen(m);
  if (!(f.spacing_x_mm > 0.0) || !(f.spacing_y_mm > 0.0) || !std::isfinite(f.spacing_x_mm) || !std::isfinite(f.spacing_y_mm) ||
      !finite(f.image_to_reference) || !std::isfinite(f.t_s)) {
    countBad(what + " has a non-positive or non-finite spacing, matrix or time stamp");
    return true;
  }
  const auto* px = static_cast<const std::uint8_t*>(msg->GetScalarPointer());
  f.pixels.assign(px, px + static_cast<std::size_t>(f.width) * static_cast<std::size_t>(f.height));
  acceptImage(std::move(f));
  return true;
}

void IgtlClient::acceptImage(ReceivedFrame f) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.images;
  if (newest_ && newest_->frame.index > taken_index_) ++counters_.dropped;
  f.index = counters_.images;
  newest_ = Pending{std::move(f), Clock::now()};
  changed_.notify_all();
}

void IgtlClient::acceptTransform(const std::string& device, const ReceivedTransform& t) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.transforms;
  latest_transforms_[device] = t;
  if (device == cfg_.probe_device) {
    probe_history_.push_back(t);
    while (probe_history_.size() > cfg_.probe_history) probe_history_.pop_front();
  }
  changed_.notify_all();
}

IgtlClientConfig parseIgtlUrl(const std::string& url, IgtlClientConfig c) {
  const std::string scheme = "igtl://";
  const std::string form = "expected igtl://HOST[:PORT][?image=DEVICE&transform=DEVICE]";
  const auto fail = [&](const std::string& why) { return std::invalid_argument("'" + url + "': " + why + "; " + form); };
  if (url.rfind(scheme, 0) != 0) throw fail("not an igtl:// address");
  std::string rest = url.substr(scheme.size());
  if (const auto q = rest.find('?'); q != std::string::npos) {
    std::string query = rest.substr(q + 1);
    rest = rest.substr(0, q);
    while (!query.empty()) {
      const auto amp = query.find('&');
      const std::string item = query.substr(0, amp);
      query = amp == std::string::npos ? "" : query.substr(amp + 1);
      const auto eq = item.find('=');
      const std::string key = item.substr(0, eq), value = eq == std::string::npos ? "" : item.substr(eq + 1);
      if (value.empty() || value.size() >= IGTL_HEADER_NAME_SIZE) throw fail("'" + item + "' needs a device name of 1 to 19 characters");
      if (key == "image") c.image_device = value;
      else if (key == "transform") c.probe_device = value;
      else throw fail("unknown parameter '" + key + "'");
    }
  }
  if (const auto colon = rest.rfind(':'); colon != std::string::npos) {
    const std::string port = rest.substr(colon + 1);
    char* end = nullptr;
    const long v = std::strtol(port.c_str(), &end, 10);
    if (port.empty() || *end != '\0' || v < 1 || v > 65535) throw fail("bad port '" + port + "'");
    c.port = static_cast<int>(v);
    rest = rest.substr(0, colon);
  }
  if (rest.empty()) throw fail("no host");
  if (rest.find_first_of("/[]@ ") != std::string::npos) throw fail("bad host '" + rest + "'");
  c.host = rest;
  return c;
}

Eigen::Matrix4d probeToReferenceFromImage(const Eigen::Matrix4d& image_to_reference, int width_px, int height_px,
                                          double spacing_x_mm, double spacing_y_mm, double centre_column) {
  const Eigen::Vector3d i = image_to_reference.block<3, 1>(0, 0), j = image_to_reference.block<3, 1>(0, 1);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.block<3, 1>(0, 0) = i;        // x_E
  T.block<3, 1>(0, 1) = j.cross(i);  // y_E = z_E x x_E
  T.block<3, 1>(0, 2) = j;        // z_E
  T.block<3, 1>(0, 3) = image_to_reference.block<3, 1>(0, 3) - i * ((0.5 * (width_px - 1) - centre_column) * spacing_x_mm) -
                        j * (0.5 * (height_px - 1) * spacing_y_mm);
  return T;
}

}  // namespace sonospine::stream
