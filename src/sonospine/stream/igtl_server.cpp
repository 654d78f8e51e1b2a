#include "sonospine/stream/igtl_server.hpp"

#include <Eigen/Geometry>
#include <igtlImageMessage.h>
#include <igtlServerSocket.h>
#include <igtlTransformMessage.h>
#include <pthread.h>

#include <csignal>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace sonospine::stream {

struct IgtlServer::Sockets {
  igtl::ServerSocket::Pointer server;
  igtl::ClientSocket::Pointer client;
};

namespace {

void toIgtl(const Eigen::Matrix4d& m, igtl::Matrix4x4& out) {
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[r][c] = static_cast<float>(m(r, c));
}

void stamp(igtl::MessageBase* msg, double t_s) {
  igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
  ts->SetTime(t_s);
  msg->SetTimeStamp(ts);
}

}  // namespace

IgtlServer::IgtlServer(IgtlServerConfig cfg) : cfg_(std::move(cfg)), sockets_(new Sockets) {
  if (cfg_.queue_capacity == 0) throw std::invalid_argument("igtl server: the queue needs room for one frame");
}

IgtlServer::~IgtlServer() {
  stop();
  delete sockets_;
}

void IgtlServer::start() {
  if (running_) return;
  sockets_->server = igtl::ServerSocket::New();
  if (sockets_->server->CreateServer(cfg_.port) < 0) {
    throw std::runtime_error("OpenIGTLink server: cannot listen on port " + std::to_string(cfg_.port));
  }
  port_ = sockets_->server->GetServerPort();
  running_ = true;
  thread_ = std::thread([this] { loop(); });
}

void IgtlServer::stop() {
  if (!running_.exchange(false)) return;
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (sockets_->client) sockets_->client->CloseSocket();
  sockets_->client = nullptr;
  if (sockets_->server) sockets_->server->CloseSocket();
  sockets_->server = nullptr;
  connected_ = false;
}

bool IgtlServer::publish(IgtlFrame frame) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.published;
  if (!connected_) {
    ++counters_.dropped;
    return false;
  }
  bool kept = true;
  while (queue_.size() >= cfg_.queue_capacity) {
    queue_.pop_front();
    ++counters_.dropped;
    kept = false;
  }
  queue_.push_back(std::move(frame));
  cv_.notify_one();
  return kept;
}

IgtlCounters IgtlServer::counters() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

void IgtlServer::loop() {
  // A client that closes its end makes send() raise SIGPIPE in this thread: keep it blocked here.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGPIPE);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  igtl::ImageMessage::Pointer image = igtl::ImageMessage::New();
  igtl::TransformMessage::Pointer transform = igtl::TransformMessage::New();
  while (running_) {
    if (!sockets_->client) {
      igtl::ClientSocket::Pointer c = sockets_->server->WaitForConnection(100);
      if (c.IsNotNull()) {
        sockets_->client = c;
        std::lock_guard<std::mutex> lock(mutex_);
        queue_.clear();
        ++counters_.clients;
        connected_ = true;
      }
      continue;
    }
    IgtlFrame f;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(100), [&] { return !queue_.empty() || !running_; });
      if (queue_.empty()) continue;
      f = std::move(queue_.front());
      queue_.pop_front();
    }
    if (f.width <= 0 || f.height <= 0 || f.pixels.size() != static_cast<std::size_t>(f.width) * static_cast<std::size_t>(f.height)) {
      continue;  // a malformed frame is not sent
    }
    image->SetDeviceName(cfg_.image_device.c_str());
    image->SetDimensions(f.width, f.height, 1);
    image->SetSpacing(static_cast<float>(f.spacing_x_mm), static_cast<float>(f.spacing_y_mm), 1.0f);
    image->SetScalarTypeToUint8();
    image->SetNumComponents(1);
    igtl::Matrix4x4 m;
    toIgtl(f.image_to_reference, m);
    image->SetMatrix(m);
    stamp(image, f.t_s);
    image->AllocateScalars();
    std::memcpy(image->GetScalarPointer(), f.pixels.data(), f.pixels.size());
    image->Pack();
    transform->SetDeviceName(cfg_.transform_device.c_str());
    toIgtl(f.probe_to_reference, m);
    transform->SetMatrix(m);
    stamp(transform, f.t_s);
    transform->Pack();
    const bool ok = sockets_->client->Send(image->GetPackPointer(), static_cast<int>(image->GetPackSize())) != 0 &&
                    sockets_->client->Send(transform->GetPackPointer(), static_cast<int>(transform->GetPackSize())) != 0;
    if (!ok) {
      sockets_->client->CloseSocket();
      sockets_->client = nullptr;
      std::lock_guard<std::mutex> lock(mutex_);
      connected_ = false;
      queue_.clear();
      continue;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.sent;
  }
}

Eigen::Matrix4d imageToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m, int width_px, int height_px,
                                 double spacing_x_mm, double spacing_y_mm, double centre_column) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  const Eigen::Vector3d i = R_E.col(0), j = R_E.col(2);
  T.block<3, 1>(0, 0) = i;
  T.block<3, 1>(0, 1) = j;
  T.block<3, 1>(0, 2) = i.cross(j);
  // OpenIGTLink's IMAGE origin is the centre of the image.
  T.block<3, 1>(0, 3) = p_E_m * 1e3 + i * ((0.5 * (width_px - 1) - centre_column) * spacing_x_mm) +
                        j * (0.5 * (height_px - 1) * spacing_y_mm);
  return T;
}

Eigen::Matrix4d probeToReference(const Eigen::Matrix3d& R_E, const Eigen::Vector3d& p_E_m) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R_E;
  T.block<3, 1>(0, 3) = p_E_m * 1e3;
  return T;
}

}  // namespace sonospine::stream
